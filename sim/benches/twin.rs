//! Twin throughput on one core: control steps/s and real-time factor, for the default fidelity
//! and the physics settings that cost the most, as ratios to the default in the same process.
//!
//!     cargo bench -p quaid-sim --bench twin
//!
//! Reference (not this process): MuJoCo Ant-v5 env.step, 50 ms of simulated time, ≈ 4,990/s on
//! this machine kind (shared/anchors/PYTORCH_MUJOCO.md).

use quaid_sim::report::run_script;
use quaid_sim::scripted::Script;
use quaid_sim::{Twin, TwinConfig};

const MUJOCO_ANT_STEPS_PER_S: f64 = 4990.0;

fn measure(overrides: &str, trot: bool) -> (f64, f64) {
    let robots = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../robot");
    let config = TwinConfig::from_toml_str(overrides, "<bench>", robots).expect("bench config");
    let mut rates = Vec::new();
    let mut rtf = Vec::new();
    for seed in 0..3 {
        let mut c = config.clone();
        c.seed = seed;
        let mut twin = Twin::from_config(c.clone()).expect("twin");
        let script = if trot { Script::walk(&c.gait, &twin.robot().config).expect("gait") } else { Script::Stand };
        let s = run_script(&mut twin, &script, 30.0, |_| {});
        rates.push(s.control_steps_per_s);
        rtf.push(s.real_time_factor);
    }
    rates.sort_by(f64::total_cmp);
    rtf.sort_by(f64::total_cmp);
    (rates[1], rtf[1])
}

fn main() {
    // The 1.17 kg robot with the DC-motor envelope: quaid.toml with one line changed.
    let dir = std::env::temp_dir().join(format!("quaid-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let urdf = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../robot/urdf/quaid.urdf");
    let dc = quaid_robot::QUAID_ROBOT_CONFIG
        .replace("envelope = \"rectangular\"", "envelope = \"dc_motor\"")
        .replace("urdf/quaid.urdf", &urdf.display().to_string());
    std::fs::write(dir.join("quaid-dc.toml"), dc).expect("robot file");
    let dc_robot = format!("[robot]\nconfig = \"{}\"\n[physics]\nphysics_hz = 200.0", dir.join("quaid-dc.toml").display());
    let variants = [
        ("default (quaid-lite, 100 Hz, 1 solver iteration)", ""),
        ("200 Hz, 1 iteration", "[physics]\nphysics_hz = 200.0"),
        ("400 Hz, 1 iteration", "[physics]\nphysics_hz = 400.0"),
        ("100 Hz, 2 iterations", "[physics]\nsolver_iterations = 2"),
        ("240 Hz, 4 iterations (rapier's default)", "[physics]\nphysics_hz = 240.0\nsolver_iterations = 4"),
        ("80 Hz, 1 iteration", "[physics]\nphysics_hz = 80.0"),
        ("60 Hz, 1 iteration", "[physics]\nphysics_hz = 60.0"),
        ("default + IMU + range sensor", "[imu]\nenabled = true\n[range]\nenabled = true"),
        ("default without leg-to-leg collisions", "[physics]\nself_collisions = false"),
        ("quaid (the 1.17 kg robot), 200 Hz", "[robot]\nconfig = \"builtin:quaid\"\n[physics]\nphysics_hz = 200.0"),
        ("quaid, servos as DC motors, 200 Hz", dc_robot.as_str()),
    ];
    println!("| configuration | gait | control steps/s | × real time | ratio to default | ratio to MuJoCo Ant |");
    println!("|---|---|---|---|---|---|");
    for trot in [false, true] {
        let gait = if trot { "trot" } else { "stand" };
        let mut baseline = None;
        for (name, overrides) in variants {
            let (rate, rtf) = measure(overrides, trot);
            let base = *baseline.get_or_insert(rate);
            println!(
                "| {name} | {gait} | {rate:.0} | {rtf:.0} | {:.2} | {:.2} |",
                rate / base,
                rate / MUJOCO_ANT_STEPS_PER_S
            );
        }
    }
    std::fs::remove_dir_all(dir).ok();
}
