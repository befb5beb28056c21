//! Recovery on a known answer: the default excitation script (≈ 2 min) recorded from a twin
//! perturbed by known amounts (noise on), the nominal twin fitted to it, each parameter against
//! the truth, and the objective at the truth itself (what noise alone leaves).
//!
//!     cargo run --release -p quaid-sim --example fit_recovery -- [EVALS] [DIR]
//!
//! With DIR it only writes the perturbed twin there (twin.toml, robot.toml, robot.urdf).
use quaid_robot::excite::ExcitationConfig;
use quaid_robot::recording::{Header, Recording, SegmentInfo};
use quaid_sim::fit::params::PARAMS;
use quaid_sim::fit::{FitOptions, Fitter};
use quaid_sim::{Twin, TwinConfig};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let evals: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(600);
    let config = TwinConfig::default();
    let model = config.robot_model().unwrap();
    let (mut pc, mut pm) = (config.clone(), model.clone());
    pc.seed = 99;
    let truth = [("stall torque", 1.2), ("no-load speed", 0.85), ("body mass", 1.25), ("foot friction", 0.75)];
    for (name, f) in truth {
        let p = PARAMS.iter().find(|p| p.name == name).unwrap();
        let v = p.get(&pc, &pm) * f;
        p.set(&mut pc, &mut pm, v);
    }
    pc.servo_link.latency_s += 0.02;
    if let Some(dir) = args.get(2) {
        // The perturbed twin on disk (for `quaid record` and `quaid eval` against it).
        let path = quaid_sim::fit::write_fitted(std::path::Path::new(dir), &pc, &pm, &model, "nothing: a known perturbation of the nominal twin").unwrap();
        println!("the perturbed twin: {}", path.display());
        return;
    }
    let mut twin = Twin::new(pc.clone(), pm.clone()).unwrap();
    let excite = ExcitationConfig::default();
    let plan = excite.plan(&model.config, 0.05).unwrap();
    let header = Header::new(&model.config, 0.05, "twin", plan.iter().map(|s| SegmentInfo { name: s.name.clone(), rest_steps: s.rest_steps }).collect());
    let mut buf = Vec::new();
    let t0 = std::time::Instant::now();
    let summary = quaid_robot::record::record(&mut twin, &plan, &header, &mut buf, excite.tilt_limit_deg, std::time::Duration::from_secs(1), &|| false, &mut |_, _| {}).unwrap();
    println!("recorded {} rows in {:.2}s stopped {:?}", summary.rows, t0.elapsed().as_secs_f64(), summary.stopped);
    let rec = Recording::parse(&buf[..], "mem").unwrap();
    let fitter = Fitter::new(&rec, &config, &model, FitOptions { max_evals: evals, ..Default::default() }).unwrap();
    println!("{} windows", fitter.windows.len());
    let t1 = std::time::Instant::now();
    let zero = vec![0.0; 10];
    let (w, p) = fitter.predict(&zero, false).unwrap();
    let e = quaid_sim::fit::problem::total(&w, &p);
    println!("one replay {:.3}s nominal rms {:?} objective {:.3}", t1.elapsed().as_secs_f64(), e.rms(), e.objective());
    // The objective at the truth (what noise alone leaves).
    let tx: Vec<f64> = PARAMS.iter().map(|p| p.coordinate(p.get(&config, &model), p.get(&pc, &pm))).collect();
    let (w, p) = fitter.predict(&tx, false).unwrap();
    let e = quaid_sim::fit::problem::total(&w, &p);
    println!("at truth x={tx:.2?} rms {:?} objective {:.3}", e.rms(), e.objective());
    let mut last = 0;
    let (report, _x) = fitter.run(&mut |p| if p.evaluations >= last + 50 { last = p.evaluations; eprintln!("evals {} best {:.4} {:.0}s", p.evaluations, p.best, p.seconds) }).unwrap();
    for (p, def) in report.params.iter().zip(&PARAMS) {
        let truth = def.get(&pc, &pm);
        println!("{:28} nominal {:9.5} truth {:9.5} fitted {:9.5} ({:+5.1} %) se {:7.4} identifiable {}", p.name, p.nominal, truth, p.fitted, 100.0 * (p.fitted / truth - 1.0), p.std_error, p.identifiable);
    }
    println!("held-out before {:?}\nafter {:?}\nfit {:.3} -> {:.3}; {} evals {:.0}s", report.before_error, report.after_error, report.fit_before, report.fit_after, report.evaluations, report.seconds);
}
