//! `quaid record`'s loop and `quaid fit` on the twin: a recording that reads back, its stops, the
//! recordings a fit refuses (each named), and a fit that moves a nominal twin towards a
//! perturbed one it was recorded from.

use std::time::Duration;

use quaid_robot::excite::ExcitationConfig;
use quaid_robot::recording::{Header, Recording, SegmentInfo};
use quaid_robot::{Intervention, InterventionKind};
use quaid_sim::fit::known::{self, Perturbation};
use quaid_sim::fit::params::PARAMS;
use quaid_sim::fit::{FitOptions, Fitter};
use quaid_sim::{Twin, TwinConfig};

/// A short script (≈ 45 s): steps, short chirps and shifts, two gait bouts.
fn short_script() -> ExcitationConfig {
    let text = "[steps]\nhold_s = 0.4\n[chirp]\nduration_s = 2.0\n[shift]\ncycles = 1\n[gait]\nbouts = 2\nbout_s = 3.0\n";
    ExcitationConfig::from_toml_str(text, "test").unwrap()
}

/// Records `script` from a twin of `config` (with `perturb` applied: (parameter, factor)) into memory.
fn record(config: &TwinConfig, perturb: &[(&str, f64)], script: &ExcitationConfig) -> (Vec<u8>, quaid_robot::record::RecordSummary) {
    let (mut c, mut m) = (config.clone(), config.robot_model().unwrap());
    for (name, factor) in perturb {
        let p = PARAMS.iter().find(|p| p.name == *name).unwrap();
        let v = p.get(&c, &m) * factor;
        p.set(&mut c, &mut m, v);
    }
    let mut twin = Twin::new(c, m.clone()).unwrap();
    let plan = script.plan(&m.config, 0.05).unwrap();
    let header = Header::new(&m.config, 0.05, "twin", plan.iter().map(|s| SegmentInfo { name: s.name.clone(), rest_steps: s.rest_steps }).collect());
    let mut buf = Vec::new();
    let summary = quaid_robot::record::record(&mut twin, &plan, &header, &mut buf, script.tilt_limit_deg, Duration::from_secs(1), &|| false, &mut |_, _| {}).unwrap();
    (buf, summary)
}

fn fit_error(rec: &Recording, config: &TwinConfig) -> String {
    let model = config.robot_model().unwrap();
    match Fitter::new(rec, config, &model, FitOptions::default()) {
        Ok(_) => panic!("the recording was accepted"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn a_recording_reads_back_and_a_fit_refuses_what_it_cannot_fit() {
    let config = TwinConfig::default();
    let script = short_script();
    let (bytes, summary) = record(&config, &[], &script);
    assert_eq!(summary.stopped, None);
    let rec = Recording::parse(&bytes[..], "mem").unwrap();
    let planned: usize = script.plan(&config.robot_model().unwrap().config, 0.05).unwrap().iter().map(|s| s.targets.len()).sum();
    assert_eq!(rec.rows.len(), planned);
    assert_eq!(rec.footer.as_ref().map(|f| f.rows), Some(planned));
    assert!(rec.rows.iter().all(|r| r.telemetry.last_cmd_seq + 2 >= r.cmd.seq), "commands applied in lockstep");
    Fitter::new(&rec, &config, &config.robot_model().unwrap(), FitOptions::default()).unwrap();

    let mut wrong = rec.clone();
    wrong.header.joints.swap(0, 1);
    assert!(fit_error(&wrong, &config).contains("the wrong robot description"));
    let mut short = rec.clone();
    short.rows.truncate(200);
    assert!(fit_error(&short, &config).contains("too short: 10.0 s"));
    let mut gap = rec.clone();
    gap.rows.remove(300);
    assert!(fit_error(&gap, &config).contains("a gap after row 300"), "{}", fit_error(&gap, &config));
    let mut fell = rec.clone();
    fell.rows[400].events.push(Intervention { seq: 1, t_us: 0, kind: InterventionKind::Fell, position_m: [0.0; 2], placed_at_m: [0.0; 2] });
    assert!(fit_error(&fell, &config).contains("the robot fell at row 401"));
    let mut period = config.clone();
    period.physics.control_period_s = 0.04;
    assert!(fit_error(&rec, &period).contains("control period"));
}

#[test]
fn a_recording_stops_at_the_tilt_limit_and_keeps_what_it_recorded() {
    let mut script = short_script();
    script.tilt_limit_deg = 1.0; // a step of a hip tilts the body by more
    let (bytes, summary) = record(&TwinConfig::default(), &[], &script);
    let why = summary.stopped.expect("stopped");
    assert!(why.contains("tilted") && why.contains("in segment `step"), "{why}");
    let rec = Recording::parse(&bytes[..], "mem").unwrap();
    assert_eq!(rec.rows.len(), summary.rows);
    assert_eq!(rec.footer.and_then(|f| f.stopped), Some(why));
}

#[test]
fn a_fit_moves_the_nominal_twin_towards_the_one_recorded() {
    let config = TwinConfig::default();
    let mut noisy = config.clone();
    noisy.seed = 41;
    let (bytes, _) = record(&noisy, &[("stall torque", 1.25), ("body mass", 1.2)], &short_script());
    let rec = Recording::parse(&bytes[..], "mem").unwrap();
    let model = config.robot_model().unwrap();
    let only = vec!["stall torque".to_string(), "body mass".to_string()];
    let fitter = Fitter::new(&rec, &config, &model, FitOptions { max_evals: 60, holdout_every: 3, only, ..FitOptions::default() }).unwrap();
    let (report, _) = fitter.run(&mut |_| {}).unwrap();
    assert!(report.fit_after < report.fit_before, "{report:?}");
    assert!(report.after_error.objective < report.before_error.objective, "held out: {report:?}");
    for p in &report.params {
        assert!(p.fitted > p.nominal, "{} should grow: {p:?}", p.name);
        // Not weighed: the two trade along the force-scale valley.
        assert!(!p.identifiable && p.why_not.as_deref().is_some_and(|w| w.contains("weigh the robot")), "{p:?}");
    }
}

/// A weighed robot: its body's mass is the weight less the URDF's other links, not fitted, and
/// the fitted twin has it; a weight below the other links' is refused by name.
#[test]
fn a_weighed_robot_gives_the_fit_its_body_mass() {
    let config = TwinConfig::default();
    let model = config.robot_model().unwrap();
    let (bytes, _) = record(&config, &[("body mass", 1.2)], &short_script());
    let rec = Recording::parse(&bytes[..], "mem").unwrap();
    let body = 1.2 * model.body_inertial().0;
    let kg = model.total_mass_kg() - model.body_inertial().0 + body;
    let options = FitOptions { max_evals: 20, holdout_every: 3, weighed_kg: Some(kg), ..FitOptions::default() };
    let fitter = Fitter::new(&rec, &config, &model, FitOptions { only: vec!["stall torque".into(), "body mass".into()], ..options.clone() }).unwrap();
    let (report, x) = fitter.run(&mut |_| {}).unwrap();
    let names: Vec<&str> = report.params.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(names, ["stall torque"], "a weighed body mass is not fitted");
    let (weighed, given) = report.weighed.expect("the report says it was weighed");
    assert!((weighed - kg).abs() < 1e-12 && (given - body).abs() < 1e-9, "{:?} against {body}", report.weighed);
    let (_, fitted) = fitter.fitted_twin(&x, &config);
    assert!((fitted.body_inertial().0 - body).abs() < 1e-9 && (fitted.total_mass_kg() - kg).abs() < 1e-9);
    let too_light = model.total_mass_kg() - model.body_inertial().0;
    let Err(e) = Fitter::new(&rec, &config, &model, FitOptions { weighed_kg: Some(too_light), ..options }) else { panic!("a robot lighter than its legs was accepted") };
    assert!(e.to_string().contains("weighed mass"), "{e}");
}

/// Issue 24's known answer: a perturbation drawn by seed (stall torque, no-load speed, body mass
/// and foot friction ±10–30 %, latency +10–30 ms), recorded with the mocap and readback noise and
/// the PWM jitter on, the robot weighed (`--weighed-kg`: its body mass given), the other nine
/// parameters fitted: every one the report calls identifiable within 10 % of the truth (latency
/// and centre of mass within 5 ms and 5 mm), the perturbed ones among them, and the held-out
/// error at least 5× lower.
///
/// Seed 2 only, the hardest of the three the issue asks for: with 1,000 or 600 predictions its
/// gear friction stops 10.5 % low, called identifiable, where seed 1 passes at both (measured).
/// One fit of 1,400 was about 13 min on a slow 2-core host; three put CI at 89 min of its 90 (75
/// without the 13.5 min of rebuilds `.ci/run` has since dropped). All three:
/// `fit_recovery -- 1200 --seeds 1,2,3 --weighed` (the same fits; the log in
/// `learner/results/fit-recovery/weighed-1200-seeds-1-2-3.log`, README "Bringing up your robot").
#[test]
fn a_fit_recovers_a_drawn_perturbation_within_ten_percent() {
    let config = TwinConfig::default();
    let model = config.robot_model().unwrap();
    let seed = 2;
    let (pc, pm) = Perturbation::drawn(seed).apply(&config, &model, 1000 + seed);
    let rec = known::record(&pc, &pm, &ExcitationConfig::default()).unwrap();
    // `quaid fit`'s default budget, 1,200 predictions (5–11 min a fit on 2 cores, by host).
    let options = FitOptions { weighed_kg: Some(pm.total_mass_kg()), ..FitOptions::default() };
    let (report, _) = Fitter::new(&rec, &config, &model, options).unwrap().run(&mut |_| {}).unwrap();
    let ratio = report.before_error.objective / report.after_error.objective;
    assert!(ratio >= 5.0, "held-out error only {ratio:.1}x lower: {report:?}");
    for p in &report.params {
        let def = PARAMS.iter().find(|d| d.name == p.name).unwrap();
        let truth = def.get(&pc, &pm);
        let must = known::PERTURBED.contains(&p.name.as_str()) || p.name == "latency";
        assert!(p.identifiable || !must, "{} not called identifiable: {p:?}", p.name);
        let (off, within) = if p.relative { ((p.fitted / truth - 1.0).abs(), 0.10) } else { ((p.fitted - truth).abs(), def.resolution) };
        assert!(!p.identifiable || off <= within, "{} fitted {:.5}, truth {truth:.5}", p.name, p.fitted);
    }
}

/// The robot's own timing replayed: a recording of seed 1's drawn perturbation with the noise
/// off but the PWM jitter on (latency 25 ms: 18 % of its commands superseded within a period,
/// named by no telemetry) is predicted at the true parameters to within what rounding leaves
/// (measured 0.006; at the jitter's mean for the superseded commands, 1.09).
#[test]
fn the_predictor_replays_the_robots_frame_waits() {
    let config = TwinConfig::default();
    let model = config.robot_model().unwrap();
    let (pc, pm) = Perturbation::drawn(1).apply(&config, &model, 1001);
    let quiet = quaid_sim::fit::predict::predictor_config(&pc, pc.seed);
    let rec = known::record(&quiet, &pm, &ExcitationConfig::default()).unwrap();
    assert!(rec.rows.iter().all(|r| r.telemetry.frame_wait_us.is_some()));
    let fitter = Fitter::new(&rec, &config, &model, FitOptions::default()).unwrap();
    let truth: Vec<f64> = PARAMS.iter().map(|p| p.coordinate(p.get(&config, &model), p.get(&pc, &pm))).collect();
    let (windows, predicted) = fitter.predict(&truth, false).unwrap();
    let objective = quaid_sim::fit::problem::total(&windows, &predicted).objective();
    assert!(objective < 0.05, "the objective at the truth {objective}");
}
