//! One robot of a fleet on its own thread: episodes one after another — its own heading resets,
//! interventions and outages — each transition to the learner, tagged; between episodes, the
//! gate where the coordinator's test rounds and checkpoints find it; parked while its link is
//! down, rejoining with a new episode once it answers.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, Sender};
use std::time::{Duration, Instant};

use anyhow::Result;
use quaid_models::burn::prelude::Device;
use rand_chacha::ChaCha8Rng;

use super::Member;
use crate::LearnerError;
use crate::config::TrainConfig;
use crate::env::EpisodeKind;
use crate::eval::Policy;
use crate::learner::{PolicySnapshots, TransitionSender};
use crate::record::{EpisodeRecord, RobotTag};
use crate::rtd3::{Agent, Exploration, admit, run_episode};

/// How far (updates) the learner may fall behind a twin before the twin waits for it.
const MAX_LAG_UPDATES: f64 = 64.0;

/// What all robots' threads and the coordinator share.
pub(super) struct Shared<'a> {
    pub(super) config: &'a TrainConfig,
    /// Steps collected by all robots together (a step is counted when its transition is sent).
    pub(super) step: AtomicU64,
    pub(super) total: u64,
    /// Set by the coordinator: every robot to the gate at its next episode boundary.
    pub(super) hold: AtomicBool,
    /// Set by the coordinator when the run ends early: running episodes end at their next step.
    pub(super) quit: AtomicBool,
    /// Ctrl-C.
    pub(super) stop: Option<&'a AtomicBool>,
    /// Updates the learner has made.
    pub(super) updates: &'a AtomicU64,
}

impl Shared<'_> {
    /// The updates the learner owes for `step` collected steps at `run.updates_per_step`.
    pub(super) fn owed(&self, step: u64) -> f64 {
        let start = self.config.run.warmup_steps.max(self.config.td3.batch_size) as u64;
        step.saturating_sub(start) as f64 * self.config.run.updates_per_step
    }

    pub(super) fn lag(&self) -> f64 {
        self.owed(self.step.load(Ordering::Relaxed)) - self.updates.load(Ordering::Relaxed) as f64
    }

    fn stopping(&self) -> bool {
        self.quit.load(Ordering::Relaxed) || self.stop.is_some_and(|s| s.load(Ordering::Relaxed))
    }
}

/// What a robot's thread tells the coordinator.
pub(super) enum Event {
    Episode(usize, EpisodeRecord),
    /// At the gate, waiting for an [`Order`].
    AtGate(usize),
    /// Its link went down: it is parked (why).
    Parked(usize, String),
    Rejoined(usize),
    /// Something other than the link failed: it goes to the gate and stays.
    Failed(usize, anyhow::Error),
    Tested(usize, Result<Vec<(usize, EpisodeRecord)>>),
    /// Its environment's state, its exploration stream, the transitions it has sent.
    State(usize, Result<Option<Vec<u8>>>, ChaCha8Rng, u64),
}

/// What the coordinator asks of a robot at the gate.
pub(super) enum Order {
    Go,
    /// Test episodes at these heading offsets (indices into `run.test_heading_offsets_deg`).
    Test(Vec<usize>),
    Save,
    Exit,
}

/// A robot's thread: its learner ends and its place in the fleet.
pub(super) struct RobotLoop<'a> {
    pub(super) index: usize,
    pub(super) shared: &'a Shared<'a>,
    pub(super) sender: TransitionSender,
    pub(super) policy: PolicySnapshots,
    pub(super) rng: ChaCha8Rng,
    /// Transitions sent (of collected steps).
    pub(super) sent: u64,
    pub(super) events: Sender<Event>,
    pub(super) orders: Receiver<Order>,
}

impl RobotLoop<'_> {
    pub(super) fn run(mut self, member: &mut Member) {
        let config = self.shared.config;
        let encoder = config.encoder(member.env.obs_dim(), &Device::flex());
        let tag = RobotTag { name: member.name.clone(), simulated: member.simulated };
        let (mut parked, mut failed) = (false, false);
        loop {
            let s = self.shared;
            if failed || s.hold.load(Ordering::Relaxed) || s.stopping() || s.step.load(Ordering::Relaxed) >= s.total {
                if self.events.send(Event::AtGate(self.index)).is_err() || !self.gate(member, &encoder) {
                    return;
                }
                continue;
            }
            let start = s.step.load(Ordering::Relaxed);
            let mut agent = Explorer { robot: &mut self, exploration: Exploration::new(config, &*member.env), wait: member.simulated };
            let outcome = run_episode(&mut *member.env, &encoder, EpisodeKind::Train { steps: start }, config.run.episode_steps, 0, start, &mut agent);
            let event = match outcome {
                Ok(mut record) => {
                    record.robot = Some(tag.clone());
                    if std::mem::take(&mut parked) {
                        let _ = self.events.send(Event::Rejoined(self.index));
                    }
                    Event::Episode(self.index, record)
                }
                Err(e) if matches!(e.downcast_ref::<LearnerError>(), Some(LearnerError::Stopped)) => continue,
                Err(e) if is_outage(&e) => {
                    if parked {
                        // Asked again once a second, answering the gate meanwhile.
                        let since = Instant::now();
                        while since.elapsed() < Duration::from_secs(1) && !s.hold.load(Ordering::Relaxed) && !s.stopping() {
                            std::thread::sleep(Duration::from_millis(50));
                        }
                        continue;
                    }
                    parked = true;
                    Event::Parked(self.index, format!("{e:#}"))
                }
                Err(e) => {
                    failed = true;
                    Event::Failed(self.index, e)
                }
            };
            if self.events.send(event).is_err() {
                return;
            }
        }
    }

    /// Waits at the gate for orders; false: exit.
    fn gate(&mut self, member: &mut Member, encoder: &quaid_models::GruEncoder) -> bool {
        loop {
            match self.orders.recv() {
                Ok(Order::Go) => return true,
                Ok(Order::Test(offsets)) => {
                    let records = self.test(member, encoder, &offsets);
                    let _ = self.events.send(Event::Tested(self.index, records));
                }
                Ok(Order::Save) => {
                    let state = member.env.save_state();
                    let _ = self.events.send(Event::State(self.index, state, self.rng.clone(), self.sent));
                }
                Ok(Order::Exit) | Err(_) => return false,
            }
        }
    }

    /// Test episodes with the newest policy, held for the round.
    fn test(&mut self, member: &mut Member, encoder: &quaid_models::GruEncoder, offsets: &[usize]) -> Result<Vec<(usize, EpisodeRecord)>> {
        let config = self.shared.config;
        let (actor, device) = (self.policy.newest().clone(), self.policy.device().clone());
        let tag = RobotTag { name: member.name.clone(), simulated: member.simulated };
        offsets
            .iter()
            .map(|&i| {
                let kind = EpisodeKind::Test { offset_rad: config.run.test_heading_offsets_deg[i].to_radians() };
                let mut record = run_episode(&mut *member.env, encoder, kind, config.run.episode_steps, 0, 0, &mut Policy(&actor, &device))?;
                record.robot = Some(tag.clone());
                Ok((i, record))
            })
            .collect()
    }
}

/// A link outage: the robot is parked, not the run stopped.
fn is_outage(e: &anyhow::Error) -> bool {
    use quaid_robot::LinkError;
    e.chain().any(|c| matches!(c.downcast_ref::<LearnerError>(), Some(LearnerError::Link(LinkError::Down(_) | LinkError::Timeout(_)))))
}

/// A fleet robot's training actor: [`Exploration`] with the newest policy, every transition
/// sent tagged; a twin (`wait`) waits while the learner is behind.
struct Explorer<'a, 'b> {
    robot: &'a mut RobotLoop<'b>,
    exploration: Exploration,
    wait: bool,
}

impl Agent for Explorer<'_, '_> {
    fn act(&mut self, state: &[f32]) -> Vec<f32> {
        let r = &mut *self.robot;
        let step = r.shared.step.load(Ordering::Relaxed);
        let policy = &mut r.policy;
        self.exploration.act(r.shared.config, step, &mut r.rng, || policy.act(state))
    }

    fn learn(&mut self, s: &[f32], a: &[f32], reward: f32, s2: &[f32], done: bool) -> Result<()> {
        let r = &mut *self.robot;
        admit(r.shared.stop, reward, s2, r.shared.step.load(Ordering::Relaxed))?;
        r.sender.send(s, a, reward, s2, done)?;
        r.sent += 1;
        r.shared.step.fetch_add(1, Ordering::Relaxed);
        if self.wait {
            // Waits while the learner is behind, unless it has stopped moving (it failed: the
            // next send says so) or the run is ending.
            let (mut seen, mut since) = (r.shared.updates.load(Ordering::Relaxed), Instant::now());
            while r.shared.lag() > MAX_LAG_UPDATES && !r.shared.stopping() && since.elapsed() < Duration::from_secs(5) {
                std::thread::sleep(Duration::from_micros(500));
                let now = r.shared.updates.load(Ordering::Relaxed);
                if now != seen {
                    (seen, since) = (now, Instant::now());
                }
            }
        }
        Ok(())
    }

    fn mirrors(&self) -> bool {
        self.robot.shared.config.run.mirror
    }

    fn learn_mirrored(&mut self, s: &[f32], a: &[f32], r: f32, s2: &[f32], done: bool) -> Result<()> {
        self.robot.sender.send_extra(s, a, r, s2, done)
    }

    fn done(&self) -> bool {
        let s = self.robot.shared;
        s.stopping() || s.step.load(Ordering::Relaxed) >= s.total
    }
}
