//! Runs the twin with the scripted trot and writes the body trajectory as CSV.
//!
//!     cargo run -p quaid-sim --example trajectory_csv -- [OUT.csv] [SECONDS] [stand|trot]

use quaid_sim::report::run_script;
use quaid_sim::scripted::Script;
use quaid_sim::{Twin, TwinConfig};
use std::io::Write;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = args.next().unwrap_or_else(|| "trajectory.csv".into());
    let seconds: f64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(10.0);
    let config = TwinConfig::default();
    let script = match args.next().as_deref() {
        Some("stand") => Script::Stand,
        _ => Script::walk(&config.gait, &quaid_sim::RobotModel::builtin().config)?,
    };
    let mut twin = Twin::from_config(config)?;
    let mut file = std::io::BufWriter::new(std::fs::File::create(&out)?);
    writeln!(file, "t_s,x_m,y_m,z_m,qw,qx,qy,qz,yaw_rad,tilt_rad")?;
    let mut result = Ok(());
    let summary = run_script(&mut twin, &script, seconds, |s| {
        let t = s.truth;
        let [w, x, y, z] = t.quat_wxyz;
        let [px, py, pz] = t.position_m;
        if result.is_ok() {
            result = writeln!(file, "{:.3},{px},{py},{pz},{w},{x},{y},{z},{},{}", t.time_s, t.yaw_rad, t.tilt_rad);
        }
    });
    result?;
    file.flush()?;
    eprintln!("wrote {out}: {} rows, moved {:.3} m forward, {} interventions", summary.control_steps, summary.forward_m, summary.interventions);
    Ok(())
}
