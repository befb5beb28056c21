//! The `[link]` section: it picks the in-process twin (the default, no broker needed) or MQTT (to
//! `quaid twin` or to the hardware), and holds the broker settings. Opening the link is the
//! `quaid` binary's job (`open_link`), the one place that knows both the twin and MQTT.
//!
//! ```toml
//! [link]
//! kind = "mqtt"                       # or "in_process"
//! broker = "mqtts://broker.lab:8883"  # mqtt:// for plain TCP
//! robot = "quaid1"
//! username = "trainer"
//! password_env = "QUAID_MQTT_PASSWORD" # or password = "..."
//! [link.tls]                          # mqtts:// only; without ca the system roots are used
//! ca = "ca.crt"
//! ```

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::{BrokerConfig, TlsFiles, check_robot_id, parse_url};
use crate::LinkError;

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LinkKind {
    /// The twin in this process, in lockstep.
    #[default]
    InProcess,
    /// A robot (hardware or `quaid twin`) through an MQTT broker.
    Mqtt,
}

/// The `[link]` section.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkConfig {
    #[serde(default)]
    pub kind: LinkKind,
    #[serde(default = "default_broker")]
    pub broker: String,
    /// Robot id, `[a-z0-9_-]{1,32}` (required for mqtt, unless `robots` lists them).
    #[serde(default)]
    pub robot: String,
    /// A fleet: several robots training one policy, one id each (for `in_process`, names of
    /// in-process twins). Two or more make `quaid train` a fleet run.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub robots: Vec<String>,
    /// Which of `robots` are twins (`quaid twin`), not hardware: their transitions are tagged
    /// so, and their loops wait for the learner rather than let it fall behind. In-process:
    /// all of them.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub simulated: Vec<String>,
    pub username: Option<String>,
    pub password: Option<String>,
    /// Name of an environment variable holding the password (keeps it out of the file).
    pub password_env: Option<String>,
    #[serde(default)]
    pub tls: TlsFiles,
    #[serde(default = "default_connect_timeout_ms")]
    pub connect_timeout_ms: u64,
    /// How long the trainer waits for a telemetry sample before calling the robot lost.
    #[serde(default = "default_telemetry_timeout_ms")]
    pub telemetry_timeout_ms: u64,
    /// Bounded queue capacity (inbound messages, outbound requests). Not a configuration key
    /// (1024 messages: 50 s of telemetry at 20 Hz).
    #[serde(skip, default = "default_queue")]
    pub queue: usize,
    /// How long the trainer rides out a link outage (broker down, robot silent or offline),
    /// seconds, before it gives up with an error; 0: give up at the first timeout.
    #[serde(default = "default_outage_limit_s")]
    pub outage_limit_s: f64,
    /// Directory that the TLS paths resolve against.
    #[serde(skip)]
    pub base_dir: PathBuf,
}

fn default_broker() -> String {
    "mqtt://127.0.0.1:1883".into()
}
fn default_outage_limit_s() -> f64 {
    300.0
}
fn default_connect_timeout_ms() -> u64 {
    5000
}
fn default_telemetry_timeout_ms() -> u64 {
    1000
}
fn default_queue() -> usize {
    1024
}

impl Default for LinkConfig {
    fn default() -> Self {
        Self::from_toml_str("", "<default>", ".".into()).unwrap_or_else(|e| panic!("the default link configuration is invalid: {e}"))
    }
}

impl LinkConfig {
    /// Reads the `[link]` table of a TOML document (other tables are left to their owners;
    /// no `[link]` means in-process).
    pub fn from_toml_str(text: &str, origin: &str, base_dir: PathBuf) -> Result<Self, LinkError> {
        let err = |message: String| LinkError::Config { origin: origin.to_string(), message };
        let mut table = text.parse::<toml::Table>().map_err(|e| err(e.to_string()))?;
        let link = table.remove("link").unwrap_or_else(|| toml::Value::Table(toml::Table::new()));
        let mut config: Self = link.try_into().map_err(|e: toml::de::Error| err(format!("[link]: {e}")))?;
        config.base_dir = base_dir;
        config.broker_config().map_err(|e| match e {
            LinkError::Config { message, .. } => err(message),
            other => other,
        })?;
        Ok(config)
    }

    /// Reads a file's `[link]` section; relative TLS paths resolve against its directory.
    pub fn load(path: &Path) -> Result<Self, LinkError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| LinkError::Config { origin: path.display().to_string(), message: format!("cannot read it: {e}") })?;
        let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        Self::from_toml_str(&text, &path.display().to_string(), dir)
    }

    /// The broker settings, checked: URL, robot id, credentials, TLS files.
    pub fn broker_config(&self) -> Result<BrokerConfig, LinkError> {
        let err = |message: String| LinkError::Config { origin: "[link]".into(), message };
        let url = parse_url(&self.broker).map_err(|m| err(format!("broker: {m}")))?;
        for (i, id) in self.robots.iter().enumerate() {
            if self.robots[..i].contains(id) {
                return Err(err(format!("robots: `{id}` is listed twice")));
            }
        }
        if !self.robots.is_empty() && !self.robot.is_empty() {
            return Err(err(format!("give either robot = \"{}\" or a list in robots, not both", self.robot)));
        }
        if let Some(id) = self.simulated.iter().find(|id| !self.robots.contains(id)) {
            return Err(err(format!("simulated: `{id}` is not one of robots = {:?}", self.robots)));
        }
        if self.kind == LinkKind::InProcess {
            return Ok(BrokerConfig::new(&self.broker));
        }
        // A fleet: each robot's link checked (its login and password as `{robot}` makes them).
        if let Some(first) = self.robots.first() {
            for id in &self.robots {
                check_robot_id(id).map_err(|m| err(format!("robots: `{id}`: {m}")))?;
                self.for_robot(id).broker_config().map_err(|e| match e {
                    LinkError::Config { message, .. } => err(format!("robot `{id}`: {message}")),
                    other => other,
                })?;
            }
            return self.for_robot(first).broker_config();
        }
        check_robot_id(&self.robot).map_err(|m| err(format!("robot: {m} (kind = \"mqtt\" needs the robot's id, or a list in robots)")))?;
        let password = match (&self.password, &self.password_env) {
            (Some(_), Some(_)) => return Err(err("give either password or password_env, not both".into())),
            (Some(p), None) => Some(p.clone()),
            (None, Some(var)) => {
                Some(std::env::var(var).map_err(|_| err(format!("password_env: the environment variable {var} is not set")))?)
            }
            (None, None) => None,
        };
        if password.is_some() && self.username.is_none() {
            return Err(err("a password needs a username".into()));
        }
        let has_tls = self.tls != TlsFiles::default();
        if has_tls && !url.tls {
            return Err(err(format!("[link.tls] is set but the broker URL `{}` is not mqtts://", self.broker)));
        }
        if self.tls.cert.is_some() != self.tls.key.is_some() {
            return Err(err("[link.tls]: cert and key go together (client authentication)".into()));
        }
        let resolve = |p: &Option<PathBuf>| p.as_ref().map(|p| crate::resolve_relative(&self.base_dir, &p.to_string_lossy()));
        if !(1..=60_000).contains(&self.connect_timeout_ms) || !(1..=60_000).contains(&self.telemetry_timeout_ms) {
            return Err(err("connect_timeout_ms and telemetry_timeout_ms must be in 1..=60000".into()));
        }
        if !(self.outage_limit_s.is_finite() && (0.0..=86_400.0).contains(&self.outage_limit_s)) {
            return Err(err(format!("outage_limit_s = {} must be in 0..=86400 seconds", self.outage_limit_s)));
        }
        if !(1..=1_000_000).contains(&self.queue) {
            return Err(err(format!("queue = {} must be in 1..=1000000", self.queue)));
        }
        Ok(BrokerConfig {
            url: self.broker.clone(),
            username: self.username.clone(),
            password,
            tls: TlsFiles { ca: resolve(&self.tls.ca), cert: resolve(&self.tls.cert), key: resolve(&self.tls.key) },
            connect_timeout: Duration::from_millis(self.connect_timeout_ms),
            queue: self.queue,
        })
    }

    /// The robots of a fleet run, each with whether it is a twin (none: a one-robot run).
    pub fn fleet(&self) -> Vec<(String, bool)> {
        match self.robots.len() {
            0 | 1 => Vec::new(),
            _ => self.robots.iter().map(|id| (id.clone(), self.kind == LinkKind::InProcess || self.simulated.contains(id))).collect(),
        }
    }

    /// The link to one robot of a fleet: this one with `robot = id` and no list, `{robot}` in
    /// `username` and `password_env` replaced by the id (a broker whose client ids are the
    /// logins, as the shipped one, needs a login per robot: `username = "trainer-{robot}"`).
    pub fn for_robot(&self, id: &str) -> Self {
        let each = |s: &Option<String>| s.as_ref().map(|s| s.replace("{robot}", id));
        Self { robot: id.into(), robots: Vec::new(), simulated: Vec::new(), username: each(&self.username), password_env: each(&self.password_env), ..self.clone() }
    }

    pub fn telemetry_timeout(&self) -> Duration {
        Duration::from_millis(self.telemetry_timeout_ms)
    }

    pub fn outage_limit(&self) -> Duration {
        Duration::from_secs_f64(self.outage_limit_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<LinkConfig, String> {
        LinkConfig::from_toml_str(text, "t", ".".into()).map_err(|e| e.to_string())
    }

    #[test]
    fn defaults_to_the_in_process_twin() {
        assert_eq!(parse("").unwrap().kind, LinkKind::InProcess);
        assert_eq!(parse("[gait]\nfrequency_hz = 2.0").unwrap().kind, LinkKind::InProcess);
    }

    #[test]
    fn mqtt_settings_are_checked_with_clear_errors() {
        assert!(matches!(LinkConfig::from_toml_str("[link]\nkind = \"mqtt\"", "t", ".".into()), Err(LinkError::Config { .. })));
        let ok = parse("[link]\nkind = \"mqtt\"\nbroker = \"mqtt://10.0.0.2:18830\"\nrobot = \"twin-0\"\nusername = \"u\"\npassword = \"p\"").unwrap();
        let b = ok.broker_config().unwrap();
        assert_eq!((b.username.as_deref(), b.password.as_deref()), (Some("u"), Some("p")));
        for (text, needle) in [
            ("[link]\nkind = \"mqtt\"\nbroker = \"http://x:1\"\nrobot = \"r\"", "mqtt:// or mqtts://"),
            ("[link]\nkind = \"mqtt\"\nbroker = \"mqtt://x:99999\"\nrobot = \"r\"", "port"),
            ("[link]\nkind = \"mqtt\"\nbroker = \"mqtt://x:1\"", "robot id"),
            ("[link]\nkind = \"mqtt\"\nrobot = \"Big Robot\"", "robot id"),
            ("[link]\nkind = \"mqtt\"\nrobot = \"r\"\npassword = \"p\"", "needs a username"),
            ("[link]\nkind = \"mqtt\"\nrobot = \"r\"\nusername = \"u\"\npassword_env = \"QUAID_TEST_SURELY_UNSET\"", "QUAID_TEST_SURELY_UNSET"),
            ("[link]\nkind = \"mqtt\"\nrobot = \"r\"\n[link.tls]\nca = \"ca.pem\"", "not mqtts://"),
            ("[link]\nkind = \"mqtts\"", "kind"),
            ("[link]\nbrokr = \"mqtt://x:1\"", "brokr"),
            ("[link]\nkind = \"mqtt\"\nrobots = [\"a\", \"a\"]", "`a` is listed twice"),
            ("[link]\nkind = \"mqtt\"\nrobots = [\"a\", \"B\"]", "robots: `B`"),
            ("[link]\nkind = \"mqtt\"\nrobot = \"a\"\nrobots = [\"b\", \"c\"]", "not both"),
            ("[link]\nkind = \"mqtt\"\nrobots = [\"a\", \"b\"]\nsimulated = [\"c\"]", "`c` is not one of robots"),
            ("[link]\nkind = \"mqtt\"\nrobots = [\"a\", \"b\"]\nusername = \"t-{robot}\"\npassword_env = \"QUAID_TEST_UNSET_{robot}\"", "robot `a`: password_env: the environment variable QUAID_TEST_UNSET_a"),
        ] {
            let e = parse(text).unwrap_err();
            assert!(e.contains(needle), "{text}: {e}");
        }
    }

    #[test]
    fn a_fleet_gives_each_robot_its_own_link_and_login() {
        let c = parse("[link]\nkind = \"mqtt\"\nrobots = [\"quaid1\", \"twin-1\"]\nsimulated = [\"twin-1\"]\nusername = \"trainer-{robot}\"\npassword = \"p\"").unwrap();
        assert_eq!(c.fleet(), vec![("quaid1".to_string(), false), ("twin-1".to_string(), true)]);
        let one = c.for_robot("twin-1");
        assert_eq!((one.robot.as_str(), one.username.as_deref(), one.robots.len()), ("twin-1", Some("trainer-twin-1"), 0));
        // One listed robot is no fleet; in-process twins are all simulated.
        assert!(parse("[link]\nrobots = [\"a\"]").unwrap().fleet().is_empty());
        assert_eq!(parse("[link]\nrobots = [\"a\", \"b\"]").unwrap().fleet(), vec![("a".to_string(), true), ("b".to_string(), true)]);
    }
}
