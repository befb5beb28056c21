//! A fleet: several robots — twins, hardware or a mix — training one policy. Each robot runs its
//! own episodes on its own thread ([`robot`]: heading resets, interventions, outages), all
//! feeding the one replay buffer of a [`crate::LearnerService`], every transition tagged with
//! its robot. The coordinator (the run's thread) logs each episode with its robot, and at an
//! episode boundary — every robot at its gate — runs the test rounds (their heading offsets
//! shared among the robots) and the checkpoints, each robot's episode state in the resumable one.
//! A robot whose link goes down is parked at once, the others go on, and it rejoins with a new
//! episode when it answers again.
//!
//! The schedule: the learner runs on its own thread at `run.updates_per_step` updates per
//! collected step. Twins wait for it when it falls behind (the ratio holds); hardware cannot
//! wait, and a learner falling behind real robots is said, with the ratio it reached. A fleet
//! run is not bit-reproducible (the robots' transitions interleave as they come).

mod robot;

use std::sync::atomic::Ordering;
use std::sync::mpsc::{Sender, channel};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use quaid_models::GruEncoder;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::env::Environment;
use crate::learner::Concurrent;
use crate::learning::Learner;
use crate::logs::write_episode;
use crate::record::mean_round;
use crate::rtd3::SyncLearner;
use crate::run::{Progress, Run};
use robot::{Event, Order, RobotLoop, Shared};

/// One robot of a fleet.
pub struct Member {
    /// Its id (`[link] robots`).
    pub name: String,
    /// A twin (in-process or `quaid twin`), not hardware.
    pub simulated: bool,
    pub env: Box<dyn Environment + Send>,
}

/// A fleet run's `env.bin`: where each robot stood.
#[derive(Serialize, Deserialize)]
struct Saved {
    robots: Vec<SavedRobot>,
}

#[derive(Clone, Serialize, Deserialize)]
struct SavedRobot {
    name: String,
    env: Vec<u8>,
    rng: ChaCha8Rng,
    transitions: u64,
}

/// Trains the fleet until `p.total` steps; returns the learner to finish. On failure
/// everything is saved (as [`Run::salvage`]).
pub(crate) fn train(run: &mut Run, members: &mut [Member], encoder: &GruEncoder, sync: SyncLearner, p: &mut Progress, saved: Option<&[u8]>) -> Result<Box<dyn Learner>> {
    let config = run.config;
    let saved: Option<Saved> = saved.map(postcard::from_bytes).transpose().context("the checkpoint's env.bin is not a fleet's (was the run trained on one robot?)")?;
    let mut rngs = Vec::new();
    let mut tally = Vec::new();
    for (i, m) in members.iter_mut().enumerate() {
        match saved.as_ref().and_then(|s| s.robots.iter().find(|r| r.name == m.name)) {
            Some(r) => {
                m.env.load_state(&r.env).with_context(|| format!("resuming robot `{}`", m.name))?;
                rngs.push(r.rng.clone());
                tally.push(r.transitions);
            }
            None => {
                rngs.push(ChaCha8Rng::seed_from_u64(config.seed ^ 0xf1ee_7000 ^ i as u64));
                tally.push(0);
            }
        }
    }
    for r in saved.iter().flat_map(|s| &s.robots).filter(|r| !members.iter().any(|m| m.name == r.name)) {
        eprintln!("robot `{}` trained in this run before but is not in the fleet now: it sits this one out", r.name);
    }
    let mut learner = Concurrent::with_tally(sync, tally.clone());
    let updates = learner.service().update_counter();
    let stop = run.options.stop.clone();
    let shared = Shared { config, step: p.step.into(), total: p.total, hold: false.into(), quit: false.into(), stop: stop.as_deref(), updates: &updates };
    let metrics: Vec<&'static str> = members[0].env.metrics().iter().map(|(n, _)| *n).collect();
    let names: Vec<String> = members.iter().map(|m| m.name.clone()).collect();
    run.fleet = Some((names.clone(), learner.service().tally_handle()));
    let hardware = members.iter().any(|m| !m.simulated);
    let outcome = std::thread::scope(|scope| {
        let (events, inbox) = channel();
        let mut orders = Vec::new();
        for (index, ((member, rng), sent)) in members.iter_mut().zip(rngs).zip(tally).enumerate() {
            let (tx, rx) = channel();
            orders.push(tx);
            let service = learner.service();
            let robot = RobotLoop { index, shared: &shared, sender: service.sender_for(index as u16), policy: service.snapshots(), rng, sent, events: events.clone(), orders: rx };
            std::thread::Builder::new().name(format!("quaid-robot-{index}")).spawn_scoped(scope, move || robot.run(member)).expect("spawning a robot's thread");
        }
        drop(events);
        let mut c = Coordinator { run, shared: &shared, names: &names, metrics: &metrics, orders, inbox, at_gate: vec![false; names.len()], parked: vec![None; names.len()], hardware, warned_lag: 0.0 };
        let outcome = c.train(&mut learner, encoder, p);
        // A failure: every robot to the gate, where it stands saved with everything else.
        let outcome = outcome.map_err(|e| {
            shared.quit.store(true, Ordering::Relaxed);
            let state = c.states(p);
            p.step = shared.step.load(Ordering::Relaxed);
            (e, state)
        });
        for o in &c.orders {
            let _ = o.send(Order::Exit);
        }
        outcome
    });
    match outcome {
        Ok(()) => Ok(Box::new(learner)),
        Err((e, state)) => {
            // A robot that failed because the learner had (a diverged update, say): the learner's error.
            let e = learner.failure().unwrap_or(e);
            Err(run.salvage(e, p, Box::new(learner), encoder, state))
        }
    }
}

struct Coordinator<'a, 'r> {
    run: &'a mut Run<'r>,
    shared: &'a Shared<'a>,
    names: &'a [String],
    metrics: &'a [&'static str],
    orders: Vec<Sender<Order>>,
    inbox: std::sync::mpsc::Receiver<Event>,
    at_gate: Vec<bool>,
    /// Since when each robot is parked.
    parked: Vec<Option<Instant>>,
    hardware: bool,
    /// The learner's lag last said (updates).
    warned_lag: f64,
}

impl Coordinator<'_, '_> {
    fn train(&mut self, learner: &mut Concurrent, encoder: &GruEncoder, p: &mut Progress) -> Result<()> {
        let config = self.run.config;
        let (mut test_due, mut checkpoint_due) = (false, false);
        let mut last_checkpoint = p.step;
        loop {
            if self.run.stop().is_some_and(|s| s.load(Ordering::Relaxed)) {
                return Err(crate::LearnerError::Stopped.into());
            }
            let finished = self.shared.step.load(Ordering::Relaxed) >= self.shared.total;
            if (test_due || checkpoint_due || finished) && !self.shared.hold.load(Ordering::Relaxed) {
                self.shared.hold.store(true, Ordering::Relaxed);
            }
            if self.shared.hold.load(Ordering::Relaxed) && self.at_gate.iter().all(|g| *g) {
                p.step = self.shared.step.load(Ordering::Relaxed);
                let untested = p.last.as_ref().is_none_or(|l| l.after_step != p.step);
                if test_due || (finished && untested) {
                    test_due = !self.test_round(learner, encoder, p)?;
                }
                let every = config.run.checkpoint_every_steps;
                if checkpoint_due || finished {
                    if every > 0 && p.step / every > last_checkpoint / every {
                        learner.save(&self.run.dir.latest(), encoder, p.step, p.last.as_ref())?;
                    }
                    let state = self.states(p)?;
                    self.run.save_resumable(p, learner, encoder, state)?;
                    (checkpoint_due, last_checkpoint) = (false, p.step);
                }
                if finished && !test_due {
                    return Ok(());
                }
                self.shared.hold.store(false, Ordering::Relaxed);
                for (o, g) in self.orders.iter().zip(&mut self.at_gate) {
                    *g = false;
                    let _ = o.send(Order::Go);
                }
            }
            let event = match self.inbox.recv_timeout(Duration::from_millis(100)) {
                Ok(e) => e,
                Err(std::sync::mpsc::RecvTimeoutError::Timeout) => continue,
                Err(_) => anyhow::bail!("every robot's thread has stopped"),
            };
            match event {
                Event::Episode(i, mut record) => {
                    // A robot parked during a test round comes back with an episode.
                    if let Some(t) = self.parked[i].take() {
                        self.say(format!("robot `{}` rejoined after {:.0} s", self.names[i], t.elapsed().as_secs_f64()));
                    }
                    p.step = self.shared.step.load(Ordering::Relaxed);
                    record.episode = p.episode;
                    self.run.trained(p, record.start_step, &record)?;
                    p.episode += 1;
                    test_due |= p.episode.is_multiple_of(config.run.test_every);
                    let every = config.run.checkpoint_every_steps;
                    checkpoint_due |= every > 0 && p.step / every > last_checkpoint / every;
                    self.say_lag(i);
                }
                Event::AtGate(i) => self.at_gate[i] = true,
                Event::Parked(i, why) => {
                    self.parked[i] = Some(Instant::now());
                    self.say(format!("robot `{}` parked (the others go on; it rejoins when it answers): {why}", self.names[i]));
                }
                Event::Rejoined(i) => {
                    let s = self.parked[i].take().map_or(0.0, |t| t.elapsed().as_secs_f64());
                    self.say(format!("robot `{}` rejoined after {s:.0} s", self.names[i]));
                }
                Event::Failed(i, e) => return Err(e.context(format!("robot `{}`", self.names[i]))),
                Event::Tested(..) | Event::State(..) => {}
            }
            let limit = config.link.outage_limit_s;
            if let Some(since) = self.parked.iter().copied().collect::<Option<Vec<_>>>().and_then(|s| s.into_iter().max())
                && since.elapsed().as_secs_f64() > limit
            {
                anyhow::bail!("every robot of the fleet has been parked (its link down) for over {limit:.0} s (link.outage_limit_s)");
            }
        }
    }

    /// A test round at the gate, the heading offsets shared among the robots not parked;
    /// false: none could test (all parked).
    fn test_round(&mut self, learner: &mut Concurrent, encoder: &GruEncoder, p: &mut Progress) -> Result<bool> {
        let config = self.run.config;
        let mut pending: Vec<usize> = (0..config.run.test_heading_offsets_deg.len()).collect();
        let mut done = Vec::new();
        while !pending.is_empty() {
            let ready: Vec<usize> = (0..self.names.len()).filter(|&i| self.parked[i].is_none()).collect();
            if ready.is_empty() {
                return Ok(false);
            }
            for (k, &i) in ready.iter().enumerate() {
                let share: Vec<usize> = pending.iter().copied().skip(k).step_by(ready.len()).collect();
                let _ = self.orders[i].send(Order::Test(share));
            }
            let mut answers = 0;
            while answers < ready.len() {
                match self.inbox.recv().context("a robot's thread stopped during a test round")? {
                    Event::Tested(_, Ok(records)) => {
                        answers += 1;
                        done.extend(records);
                    }
                    Event::Tested(i, Err(e)) => {
                        answers += 1;
                        // Its link went down: parked; another robot runs its offsets.
                        self.parked[i] = Some(Instant::now());
                        self.say(format!("robot `{}` parked during a test round: {e:#}", self.names[i]));
                    }
                    Event::Failed(i, e) => return Err(e.context(format!("robot `{}`", self.names[i]))),
                    _ => {}
                }
            }
            pending.retain(|o| !done.iter().any(|(d, _)| d == o));
        }
        done.sort_by_key(|(o, _)| *o);
        let names = self.metrics;
        let mut records = Vec::new();
        for (_, mut r) in done {
            (r.episode, r.start_step) = (p.episode, p.step);
            write_episode(self.run.episodes_csv(), &r)?;
            records.push(r);
        }
        let round = mean_round(p.step, &records, names);
        self.run.tested(p, learner, encoder, round)?;
        Ok(true)
    }

    /// Every robot's state, saved at the gate (each robot gets there within an episode): the
    /// fleet's `env.bin`, or None where one cannot be saved.
    fn states(&mut self, p: &mut Progress) -> Result<Option<Vec<u8>>> {
        let deadline = Instant::now() + Duration::from_secs(120);
        while !self.at_gate.iter().all(|g| *g) {
            match self.inbox.recv_timeout(deadline.saturating_duration_since(Instant::now())) {
                Ok(Event::AtGate(i)) => self.at_gate[i] = true,
                Ok(Event::Episode(_, mut record)) => {
                    (p.step, record.episode) = (self.shared.step.load(Ordering::Relaxed), p.episode);
                    self.run.trained(p, record.start_step, &record)?;
                    p.episode += 1;
                }
                Ok(_) => {}
                Err(_) => anyhow::bail!("a robot did not come to a stop within 120 s"),
            }
        }
        for o in &self.orders {
            let _ = o.send(Order::Save);
        }
        let mut robots = vec![None; self.names.len()];
        while robots.iter().any(Option::is_none) {
            if let Event::State(i, state, rng, transitions) = self.inbox.recv().context("a robot's thread stopped while saving")? {
                robots[i] = Some(state.with_context(|| format!("saving robot `{}`", self.names[i]))?.map(|env| SavedRobot { name: self.names[i].clone(), env, rng, transitions }));
            }
        }
        let robots: Option<Vec<SavedRobot>> = robots.into_iter().flatten().collect();
        robots.map(|robots| postcard::to_allocvec(&Saved { robots }).map_err(Into::into)).transpose()
    }

    /// Hardware cannot wait for the learner: says when it falls behind by another episode's updates.
    fn say_lag(&mut self, _robot: usize) {
        let config = self.run.config;
        let lag = self.shared.lag();
        let episode = config.run.episode_steps as f64 * config.run.updates_per_step;
        if self.hardware && lag > episode && lag > 2.0 * self.warned_lag.max(episode / 2.0) {
            self.warned_lag = lag;
            let step = self.shared.step.load(Ordering::Relaxed);
            let ratio = self.shared.updates.load(Ordering::Relaxed) as f64 / (step as f64).max(1.0);
            self.say(format!(
                "the learner is {lag:.0} updates behind the robots ({ratio:.2} updates per step so far, run.updates_per_step = {}): hardware does not wait — fewer robots, a lower updates_per_step or a faster machine",
                config.run.updates_per_step
            ));
        }
    }

    fn say(&self, line: String) {
        match self.run.bar.is_hidden() {
            true => eprintln!("{line}"),
            false => self.run.bar.println(line),
        }
    }
}
