//! `quaid sim`: the twin in-process with a scripted command source.

use anyhow::{Context, Result};
use quaid_sim::report::{Summary, run_script};
use quaid_sim::scripted::Script;
use quaid_sim::{Twin, TwinConfig};

use super::args::{Gait, SimArgs};

pub fn sim(args: SimArgs) -> Result<()> {
    let mut config = match &args.config {
        Some(path) => TwinConfig::load(path)?,
        None => TwinConfig::default(),
    };
    if let Some(seed) = args.seed {
        config.seed = seed;
    }
    anyhow::ensure!(args.duration.is_finite() && args.duration > 0.0, "--duration must be a positive number of seconds, got {}", args.duration);
    if let Gait::Crawl = args.gait {
        config.gait.pattern = quaid_robot::GaitPattern::Crawl;
        config.gait.duty = 0.75;
        config.gait.frequency_hz = 1.0;
    }
    let gait = config.gait.clone();
    let margin_config = args.margin.then(|| config.clone());
    let mut twin = Twin::from_config(config).context("building the twin")?;
    let margin = margin_config.map(|c| quaid_sim::margin::stand_and_gait(&c, twin.robot())).transpose().context("measuring the torque margin")?;
    let script = match args.gait {
        Gait::Stand => Script::Stand,
        Gait::Trot | Gait::Crawl => Script::walk(&gait, &twin.robot().config)?,
    };
    if let (Script::Walk(w), false) = (&script, args.json) {
        let (p, mm) = (&w.gait.params, |v: Option<f64>| v.unwrap_or(0.0) * 1000.0);
        println!(
            "gait             {:?} at {} Hz: stride {:.0} mm, lift {:.0} mm, hip {:.0} mm above the foot; the servos' fastest turn {:.2} rad/s (rated {:.2})",
            p.pattern, p.frequency_hz, mm(p.stride_m), mm(p.lift_m), mm(p.height_m), w.gait.peak_joint_speed(), twin.robot().config.servo.rated_speed_rad_s()
        );
    }
    #[cfg(feature = "rerun")]
    let mut recorder = args.rerun.as_deref().map(|f| quaid_lab::recording::Recorder::create(f, &format!("quaid sim --gait {}", clap::ValueEnum::to_possible_value(&args.gait).expect("no gait is skipped").get_name()))).transpose()?;
    #[cfg(not(feature = "rerun"))]
    anyhow::ensure!(args.rerun.is_none(), "{}", super::NO_RERUN);
    let mut rows = String::from("t_s,x_m,y_m,z_m,yaw_rad,tilt_rad\n");
    let summary = run_script(&mut twin, &script, args.duration, |s| {
        let t = s.truth;
        let [x, y, z] = t.position_m;
        rows.push_str(&format!("{:.3},{x},{y},{z},{},{}\n", t.time_s, t.yaw_rad, t.tilt_rad));
        #[cfg(feature = "rerun")]
        if let Some(r) = recorder.as_mut() {
            r.keep(|r| r.script_step(s));
        }
    });
    #[cfg(feature = "rerun")]
    let recording = recorder.map_or(Ok(()), |r| r.finish());
    #[cfg(not(feature = "rerun"))]
    let recording: Result<()> = Ok(());
    if let Some(path) = &args.csv {
        std::fs::write(path, rows).with_context(|| format!("writing the trajectory to {}", path.display()))?;
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print_summary(&summary);
    }
    if let Some([stand, walk]) = margin {
        let table = quaid_sim::margin::table(&stand, &walk);
        if args.json { eprint!("{table}") } else { print!("{table}") }
    }
    recording.context("the Rerun recording (everything else is written)")
}

fn print_summary(s: &Summary) {
    println!("simulated        {:.1} s ({} control steps)", s.simulated_s, s.control_steps);
    println!("distance         {:.3} m ({:+.3} m along the start heading)", s.distance_m, s.forward_m);
    println!("height           mean {:.4} m, min {:.4} m (nominal {:.4} m)", s.mean_height_m, s.min_height_m, s.nominal_height_m);
    println!("max tilt         {:.1}°", s.max_tilt_deg);
    println!("interventions    {}", s.interventions);
    println!("speed            {:.0} control steps/s, {:.0}× real time", s.control_steps_per_s, s.real_time_factor);
}
