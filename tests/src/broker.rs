//! A private Eclipse Mosquitto for one test: its own port, password file and ACL; killed on drop.
//!
//! Users (password = user name + "-pw"): `robot` and `trainer` have the protocol's rights on
//! `quaid/#`; `observer` may read everything and write nothing.

use std::net::{TcpListener, TcpStream};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use quaid_robot::mqtt::BrokerConfig;

const ACL: &str = "\
user robot
topic read quaid/+/cmd
topic read quaid/+/estop
topic write quaid/+/telemetry
topic write quaid/+/mocap
topic write quaid/+/event
topic readwrite quaid/+/status

user trainer
topic write quaid/+/cmd
topic readwrite quaid/+/estop
topic read quaid/+/telemetry
topic read quaid/+/mocap
topic read quaid/+/event
topic read quaid/+/status

user observer
topic read quaid/#
";

pub const USERS: [&str; 3] = ["robot", "trainer", "observer"];

pub fn password(user: &str) -> String {
    format!("{user}-pw")
}

pub struct Broker {
    pub port: u16,
    /// The CA that signed the broker's certificate, when it listens with TLS.
    pub ca: Option<PathBuf>,
    pub dir: PathBuf,
    mosquitto: PathBuf,
    child: Child,
}

fn require(tool: &str) -> PathBuf {
    for dir in std::env::var("PATH").unwrap_or_default().split(':').chain(["/usr/sbin", "/usr/bin"]) {
        let path = PathBuf::from(dir).join(tool);
        if path.is_file() {
            return path;
        }
    }
    panic!("`{tool}` is not installed: the MQTT tests need Eclipse Mosquitto (apt-get install -y mosquitto mosquitto-clients)");
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr()).expect("a free local port").port()
}

impl Broker {
    /// Starts mosquitto on a free loopback port and waits until it accepts connections.
    pub fn start() -> Self {
        Self::launch(false)
    }

    /// Mosquitto with the shipped deployment settings: robot/mosquitto/acl, every client's id
    /// its login (`use_username_as_clientid`), and these `users` (password `<user>-pw`).
    pub fn start_shipped(users: &[&str]) -> Self {
        let acl = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../robot/mosquitto/acl")).expect("robot/mosquitto/acl");
        Self::launch_with(false, &acl, users, "use_username_as_clientid true\n")
    }

    /// Two brokers joined by a bridge (every `quaid/#` topic both ways, QoS 1): the first as
    /// [`Broker::start`] with a `bridge` user (read and write on `quaid/#`), the second the same,
    /// connecting to the first as that user. A robot on one and a trainer on the other talk
    /// through both.
    pub fn start_bridged() -> (Self, Self) {
        let acl = format!("{ACL}\nuser bridge\ntopic readwrite quaid/#\n");
        let users = [USERS.as_slice(), &["bridge"]].concat();
        let first = Self::launch_with(false, &acl, &users, "");
        let bridge = format!(
            "connection bridge-to-first\naddress 127.0.0.1:{}\nremote_username bridge\nremote_password {}\nremote_clientid bridge\ntopic quaid/# both 1\ncleansession true\n",
            first.port,
            password("bridge")
        );
        let second = Self::launch_with(false, ACL, &USERS, &bridge);
        (first, second)
    }

    /// The same with TLS only (mqtts://), with a throw-away CA made by `openssl`.
    pub fn start_tls() -> Self {
        Self::launch(true)
    }

    fn launch(tls: bool) -> Self {
        Self::launch_with(tls, ACL, &USERS, "")
    }

    fn launch_with(tls: bool, acl_text: &str, users: &[&str], extra: &str) -> Self {
        let mosquitto = require("mosquitto");
        let passwd = require("mosquitto_passwd");
        let port = free_port();
        let dir = std::env::temp_dir().join(format!("quaid-mosquitto-{}-{port}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("broker directory");
        let pw = dir.join("passwords");
        let acl = dir.join("acl");
        std::fs::write(&acl, acl_text).expect("acl file");
        for (i, user) in users.iter().enumerate() {
            let mut cmd = Command::new(&passwd);
            cmd.arg("-b");
            if i == 0 {
                cmd.arg("-c");
            }
            let status = cmd.arg(&pw).arg(user).arg(password(user)).stderr(Stdio::null()).status().expect("mosquitto_passwd runs");
            assert!(status.success(), "mosquitto_passwd failed for {user}");
        }
        // As root, mosquitto drops to the `mosquitto` user before reading these files.
        if is_root() {
            let _ = Command::new("chown").arg("mosquitto:").arg(&pw).arg(&acl).status();
            let _ = Command::new("chmod").arg("a+rx").arg(&dir).status();
        }
        let conf = dir.join("mosquitto.conf");
        let mut text = format!(
            "listener {port} 127.0.0.1\nset_tcp_nodelay true\nmax_packet_size 2097152\nallow_anonymous false\npassword_file {}\nacl_file {}\npersistence false\nlog_dest file {}\n",
            pw.display(),
            acl.display(),
            dir.join("mosquitto.log").display()
        );
        text += extra;
        let ca = tls.then(|| {
            make_certificates(&dir);
            let f = |name: &str| dir.join(name).display().to_string();
            text += &format!("cafile {}\ncertfile {}\nkeyfile {}\n", f("ca.crt"), f("server.crt"), f("server.key"));
            dir.join("ca.crt")
        });
        std::fs::write(&conf, text).expect("broker config");
        if is_root() {
            let _ = Command::new("touch").arg(dir.join("mosquitto.log")).status();
            let _ = Command::new("chown").arg("mosquitto:").arg(dir.join("mosquitto.log")).status();
        }
        let child = spawn(&mosquitto, &dir);
        let mut broker = Self { port, ca, dir, mosquitto, child };
        broker.wait_listening();
        broker
    }

    /// Kills the broker and starts it again on the same port: every session is lost.
    pub fn restart(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        self.child = spawn(&self.mosquitto, &self.dir);
        self.wait_listening();
    }

    /// Kills the broker (SIGKILL), leaves it down for `down`, then starts it again on the same
    /// port: every session and retained message is lost.
    pub fn restart_after(&mut self, down: Duration) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        std::thread::sleep(down);
        self.child = spawn(&self.mosquitto, &self.dir);
        self.wait_listening();
    }

    /// Kills the broker for good (SIGKILL).
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// Freezes the broker (SIGSTOP) for `frozen`, then lets it go on (SIGCONT): connections
    /// stay open but nothing moves.
    pub fn freeze_for(&self, frozen: Duration) {
        let signal = |s: &str| Command::new("kill").args([s, &self.child.id().to_string()]).status().expect("kill runs");
        signal("-STOP");
        std::thread::sleep(frozen);
        signal("-CONT");
    }

    fn wait_listening(&mut self) {
        let port = self.port;
        let deadline = Instant::now() + Duration::from_secs(10);
        while TcpStream::connect(("127.0.0.1", port)).is_err() {
            if let Ok(Some(status)) = self.child.try_wait() {
                let log = std::fs::read_to_string(self.dir.join("mosquitto.log")).unwrap_or_default();
                panic!("mosquitto exited ({status}) on port {port}: {log}");
            }
            assert!(Instant::now() < deadline, "mosquitto did not listen on port {port} within 10 s");
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    pub fn url(&self) -> String {
        let scheme = if self.ca.is_some() { "mqtts" } else { "mqtt" };
        format!("{scheme}://127.0.0.1:{}", self.port)
    }

    /// Broker settings for `user` with the right password (and the test CA, with TLS).
    pub fn config(&self, user: &str) -> BrokerConfig {
        let mut config = BrokerConfig::new(self.url()).with_credentials(user, &password(user));
        config.tls.ca = self.ca.clone();
        config
    }
}

impl Drop for Broker {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// A CA and a server certificate for 127.0.0.1, signed by it.
fn make_certificates(dir: &std::path::Path) {
    let openssl = require("openssl");
    let run = |args: &[&str]| {
        let out = Command::new(&openssl).current_dir(dir).args(args).output().expect("openssl runs");
        assert!(out.status.success(), "openssl {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    };
    std::fs::write(dir.join("san.ext"), "subjectAltName=IP:127.0.0.1,DNS:localhost\n").expect("ext file");
    run(&["req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.crt", "-days", "2", "-subj", "/CN=quaid test CA"]);
    run(&["req", "-newkey", "rsa:2048", "-nodes", "-keyout", "server.key", "-out", "server.csr", "-subj", "/CN=127.0.0.1"]);
    run(&[
        "x509", "-req", "-in", "server.csr", "-CA", "ca.crt", "-CAkey", "ca.key", "-CAcreateserial", "-out", "server.crt", "-days", "2",
        "-extfile", "san.ext",
    ]);
    if is_root() {
        let _ = Command::new("chown").arg("mosquitto:").args(["server.key", "server.crt", "ca.crt"]).current_dir(dir).status();
    }
}

fn spawn(mosquitto: &PathBuf, dir: &std::path::Path) -> Child {
    Command::new(mosquitto).arg("-c").arg(dir.join("mosquitto.conf")).stdout(Stdio::null()).stderr(Stdio::null()).spawn().expect("mosquitto starts")
}

fn is_root() -> bool {
    Command::new("id").arg("-u").output().is_ok_and(|o| o.stdout.starts_with(b"0\n"))
}
