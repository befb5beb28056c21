//! Recovery on a known answer: the default excitation script (≈ 2 min) recorded from a twin
//! perturbed by known amounts (noise and jitter on), the nominal twin fitted to it, each
//! parameter against the truth, and the objective at the truth itself (what noise alone leaves).
//!
//!     cargo run --release -p quaid-sim --example fit_recovery -- [EVALS] [DIR | --noise-seed N]
//!     cargo run --release -p quaid-sim --example fit_recovery -- EVALS --seeds 1,2,3 [--bootstrap B] [--jitter-s S] [--noise-off] [--per-window] [--weighed] [--cma-seed N]
//!
//! The fixed perturbation: stall torque × 1.2, no-load speed × 0.85, body mass × 1.25, foot
//! friction × 0.75, latency + 20 ms, its noise and jitter drawn with seed 99 (or N). With DIR
//! it only writes that perturbed twin there (twin.toml, robot.toml, robot.urdf). With
//! `--seeds`, perturbations drawn by seed as issue 24 asks: those four by ±10–30 %, latency by
//! +10–30 ms.
use quaid_robot::excite::ExcitationConfig;
use quaid_sim::fit::known::{self, Perturbation};
use quaid_sim::fit::params::PARAMS;
use quaid_sim::fit::{FitOptions, Fitter};
use quaid_sim::{RobotModel, TwinConfig};

fn recover(config: &TwinConfig, model: &RobotModel, pc: &TwinConfig, pm: &RobotModel, evals: usize, bootstrap: usize) {
    let rec = known::record(pc, pm, &ExcitationConfig::default()).unwrap();
    println!("recorded {} rows, stopped {:?}", rec.rows.len(), rec.footer.as_ref().and_then(|f| f.stopped.clone()));
    // `--weighed`: the perturbed robot weighed (its body mass given, not fitted).
    let weighed_kg = std::env::args().any(|a| a == "--weighed").then(|| pm.total_mass_kg());
    // `--cma-seed N`: the optimiser's own draws (another start of the same fit).
    let seed = std::env::args().skip_while(|a| a != "--cma-seed").nth(1).and_then(|s| s.parse().ok()).unwrap_or(FitOptions::default().seed);
    let fitter = Fitter::new(&rec, config, model, FitOptions { max_evals: evals, weighed_kg, seed, ..Default::default() }).unwrap();
    let t1 = std::time::Instant::now();
    let (w, p) = fitter.predict(&vec![0.0; PARAMS.len()], false).unwrap();
    let e = quaid_sim::fit::problem::total(&w, &p);
    println!("{} windows; one prediction {:.3}s; nominal rms {:?} objective {:.3}", fitter.windows.len(), t1.elapsed().as_secs_f64(), e.rms(), e.objective());
    // The objective at the truth (what noise alone leaves).
    let tx: Vec<f64> = PARAMS.iter().filter(|p| weighed_kg.is_none() || p.name != "body mass").map(|p| p.coordinate(p.get(config, model), p.get(pc, pm))).collect();
    let (w, p) = fitter.predict(&tx, false).unwrap();
    let e = quaid_sim::fit::problem::total(&w, &p);
    println!("at truth rms {:?} objective {:.3}", e.rms(), e.objective());
    // `--per-window`: each window's objective at the truth (where the prediction is chaotic).
    if std::env::args().any(|a| a == "--per-window") {
        for (i, (w, p)) in w.iter().zip(&p).enumerate() {
            let e = quaid_sim::fit::problem::total(&[*w], std::slice::from_ref(p));
            println!("window {i} first row {} objective {:.3}", w.first_row, e.objective());
        }
    }
    let mut last = 0;
    let (mut report, x) = fitter.run(&mut |p| if p.evaluations >= last + 100 { last = p.evaluations; eprintln!("evals {} best {:.4} {:.0}s", p.evaluations, p.best, p.seconds) }).unwrap();
    if bootstrap > 0 {
        let refits = fitter.bootstrap(&rec, &x, config, bootstrap, &mut |b, p| if p.evaluations % 100 < 10 { eprintln!("resample {} evals {} best {:.4} {:.0}s", b + 1, p.evaluations, p.best, p.seconds) }).unwrap();
        for (b, r) in refits.iter().enumerate() {
            let values: Vec<String> = report.params.iter().zip(r).map(|(p, &xb)| format!("{} {:.4}", p.name, PARAMS.iter().find(|d| d.name == p.name).unwrap().value(p.nominal, xb))).collect();
            println!("refit {}: {}", b + 1, values.join(", "));
        }
        fitter.apply_bootstrap(&mut report, &x, &refits);
    }
    for p in &report.params {
        let def = PARAMS.iter().find(|d| d.name == p.name).unwrap();
        let truth = def.get(pc, pm);
        println!("{:24} nominal {:9.5} truth {:9.5} fitted {:9.5} ({:+6.1} %) se {:7.4} bootstrap {:7.4} identifiable {}", p.name, p.nominal, truth, p.fitted, 100.0 * (p.fitted / truth - 1.0), p.std_error, p.bootstrap_max_dev.unwrap_or(f64::NAN), p.identifiable);
    }
    println!("frame waits reported for {} of {} commands", report.frame_waits_reported, report.commands);
    let ratio = report.before_error.objective / report.after_error.objective;
    println!("held-out before {:?}\nafter {:?}\nheld-out objective {:.2} -> {:.2} ({ratio:.1}x); fit {:.3} -> {:.3}; {} evals {:.0}s", report.before_error.rms, report.after_error.rms, report.before_error.objective, report.after_error.objective, report.fit_before, report.fit_after, report.evaluations, report.seconds);
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let evals: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(700);
    // `--bootstrap B`: each fit checked by B resamples from the fitted twin, refitted.
    let bootstrap = args.iter().position(|a| a == "--bootstrap").and_then(|i| args.get(i + 1)?.parse().ok()).unwrap_or(0);
    // `--jitter-s S`: the PWM-phase jitter of the robot recorded and of the twin fitted (an
    // ablation: 0 gives every command the same, known delay).
    let mut config = TwinConfig::default();
    if let Some(j) = args.iter().position(|a| a == "--jitter-s").and_then(|i| args.get(i + 1)?.parse().ok()) {
        config.servo_link.jitter_s = j;
    }
    let model = config.robot_model().unwrap();
    if args.get(2).map(String::as_str) == Some("--seeds") {
        for seed in args.get(3).map(String::as_str).unwrap_or("1,2,3").split(',').filter_map(|s| s.parse::<u64>().ok()) {
            let p = Perturbation::drawn(seed);
            println!("== seed {seed}: factors {:.3?}, latency +{:.1} ms", p.factors, p.extra_latency_s * 1e3);
            let (mut pc, pm) = p.apply(&config, &model, 1000 + seed);
            // `--noise-off`: the robot recorded without measurement noise (an ablation: what the
            // predictor's timing alone leaves at the truth).
            if args.iter().any(|a| a == "--noise-off") {
                pc = quaid_sim::fit::predict::predictor_config(&pc, pc.seed);
            }
            recover(&config, &model, &pc, &pm, evals, bootstrap);
        }
        return;
    }
    // `--noise-seed N`: the same perturbation recorded with other noise and jitter draws.
    let noise_seed = args.iter().position(|a| a == "--noise-seed").and_then(|i| args.get(i + 1)?.parse().ok()).unwrap_or(99);
    let (pc, pm) = Perturbation { factors: [1.2, 0.85, 1.25, 0.75], extra_latency_s: 0.02 }.apply(&config, &model, noise_seed);
    if let Some(dir) = args.get(2).filter(|a| !a.starts_with("--")) {
        // The perturbed twin on disk (for `quaid record` and `quaid eval` against it).
        let path = quaid_sim::fit::write_fitted(std::path::Path::new(dir), &pc, &pm, &model, "nothing: a known perturbation of the nominal twin").unwrap();
        println!("the perturbed twin: {}", path.display());
        return;
    }
    recover(&config, &model, &pc, &pm, evals, bootstrap);
}
