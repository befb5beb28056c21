//! The learner ([`SyncLearner`]: replay and TD3 updates) run in the control loop (`sync`) or on
//! its own thread (`concurrent`, the learner as a service that transitions are sent to and that
//! publishes policy snapshots).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, sync_channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use anyhow::{Result, anyhow};
use quaid_models::burn::prelude::Device;
use quaid_models::{Actor, GruEncoder, Td3, td3};
use rand_chacha::ChaCha8Rng;
use rand::SeedableRng;

use crate::checkpoint::save_checkpoint;
use crate::config::TrainConfig;
use crate::record::TestRound;
use crate::learning::{Learner, LearnerState};
pub use crate::learning::Tally;
use crate::replay::Replay;
use crate::rtd3::SyncLearner;

enum ToLearner {
    /// `step`: a collected step (counts toward the warm-up and `updates_per_step`); else an
    /// extra transition, only stored (a mirror image).
    /// `robot`: which of a fleet's robots collected it (0 in a one-robot run).
    Transition { s: Vec<f32>, a: Vec<f32>, r: f32, s2: Vec<f32>, done: bool, step: bool, robot: u16 },
    Save { dir: PathBuf, encoder_path: PathBuf, step: u64, round: Option<TestRound>, reply: SyncSender<Result<()>> },
    SaveTraining { dir: PathBuf, reply: SyncSender<Result<LearnerState>> },
    Stop,
}

/// The newest policy, shared by the learner thread with every [`PolicySnapshots`].
type Board = Arc<Mutex<(u64, Actor)>>;

/// The learner as a service, on its own thread: it owns the replay buffer and the networks,
/// takes transitions from any number of robot loops ([`TransitionSender`], one per loop) and
/// publishes a policy snapshot after every actor update ([`PolicySnapshots`], one per loop).
/// Senders never wait for updates. Its warm-up and `updates_per_step` count the transitions it
/// has received from all senders together; `updates.csv`'s step column is that count.
pub struct LearnerService {
    tx: SyncSender<ToLearner>,
    board: Board,
    device: Device,
    tally: Arc<Mutex<Tally>>,
    /// Updates made so far (the learner thread counts them).
    updates: Arc<std::sync::atomic::AtomicU64>,
    /// Joins to (updates made, transitions stored).
    handle: Option<JoinHandle<Result<(u64, u64)>>>,
}

/// Sends transitions to a [`LearnerService`]; clone one for each robot loop.
#[derive(Clone)]
pub struct TransitionSender(SyncSender<ToLearner>, u16);

/// A robot loop's view of the newest policy of a [`LearnerService`].
#[derive(Clone)]
pub struct PolicySnapshots {
    board: Board,
    local: (u64, Actor),
    device: Device,
}

impl LearnerService {
    /// Starts the service with `td3`'s networks and an empty or filled `replay`; `seed` drives
    /// minibatch sampling and `log` receives `updates.csv` rows.
    pub fn start(td3: Td3, replay: Replay, seed: u64, log: Box<dyn Write + Send>, config: TrainConfig) -> Self {
        Self::from_learner(SyncLearner { td3, replay, rng: ChaCha8Rng::seed_from_u64(seed), credit: 0.0, received: 0, log, config }, Vec::new())
    }

    /// `tally`: the transitions received per robot before (a resumed fleet run's).
    fn from_learner(learner: SyncLearner, tally: Vec<u64>) -> Self {
        let (tx, rx) = sync_channel::<ToLearner>(1 << 16);
        let device = learner.td3.device().clone();
        let board = Arc::new(Mutex::new((0, learner.td3.policy())));
        let tally = Arc::new(Mutex::new(Tally { live: tally }));
        let updates = Arc::new(std::sync::atomic::AtomicU64::new(learner.td3.updates()));
        let (shared, counts, made) = (board.clone(), tally.clone(), updates.clone());
        let handle = std::thread::Builder::new()
            .name("quaid-learner".into())
            .spawn(move || learner_thread(learner, rx, shared, counts, made))
            .expect("spawning the learner thread");
        Self { tx, board, device, tally, updates, handle: Some(handle) }
    }

    pub fn sender(&self) -> TransitionSender {
        TransitionSender(self.tx.clone(), 0)
    }

    /// A sender whose transitions are tagged as robot `robot`'s (a fleet's).
    pub fn sender_for(&self, robot: u16) -> TransitionSender {
        TransitionSender(self.tx.clone(), robot)
    }

    /// Transitions received per robot tag.
    pub fn tally(&self) -> Tally {
        self.tally.lock().map(|t| t.clone()).unwrap_or_else(|p| p.into_inner().clone())
    }

    /// The count [`LearnerService::tally`] reads, shared.
    pub fn tally_handle(&self) -> Arc<Mutex<Tally>> {
        self.tally.clone()
    }

    /// Updates made so far.
    pub fn updates(&self) -> u64 {
        self.updates.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// The counter of updates made, which the learner thread keeps.
    pub fn update_counter(&self) -> Arc<std::sync::atomic::AtomicU64> {
        self.updates.clone()
    }

    pub fn snapshots(&self) -> PolicySnapshots {
        let local = self.board.lock().map(|b| b.clone()).unwrap_or_else(|p| p.into_inner().clone());
        PolicySnapshots { board: self.board.clone(), local, device: self.device.clone() }
    }

    /// Saves the networks (and `encoder`, which lives with the robot loops) into `dir`, in
    /// order with the transitions sent before.
    pub fn save(&mut self, dir: &Path, encoder: &GruEncoder, step: u64, round: Option<&TestRound>) -> Result<()> {
        // The encoder is saved here, the learner thread moves it in beside the networks.
        let encoder_path = dir.with_extension("encoder.bpk");
        if let Some(parent) = dir.parent() {
            std::fs::create_dir_all(parent)?;
        }
        encoder.save(&encoder_path)?;
        let (reply, answer) = sync_channel(1);
        let save = ToLearner::Save { dir: dir.to_path_buf(), encoder_path, step, round: round.cloned(), reply };
        self.tx.send(save).map_err(|_| self.join_error())?;
        answer.recv().map_err(|_| self.join_error())?
    }

    /// Saves everything a resumed run needs of the learner into `dir`, in order with the
    /// transitions sent before.
    pub(crate) fn save_training(&mut self, dir: &Path) -> Result<LearnerState> {
        let (reply, answer) = sync_channel(1);
        self.tx.send(ToLearner::SaveTraining { dir: dir.to_path_buf(), reply }).map_err(|_| self.join_error())?;
        answer.recv().map_err(|_| self.join_error())?
    }

    /// Stops the service after what was sent before; returns how many updates it made.
    pub fn finish(self) -> Result<u64> {
        Ok(self.finish_counts()?.0)
    }

    /// Stops the service; returns (updates made, transitions in the replay buffer).
    pub(crate) fn finish_counts(mut self) -> Result<(u64, u64)> {
        let _ = self.tx.send(ToLearner::Stop);
        match self.handle.take() {
            Some(handle) => handle.join().map_err(|_| anyhow!("the learner thread panicked"))?,
            None => Err(anyhow!("the learner thread stopped")),
        }
    }

    fn join_error(&mut self) -> anyhow::Error {
        match self.handle.take().map(JoinHandle::join) {
            Some(Ok(Err(e))) => e.context("the learner thread stopped"),
            Some(Err(_)) => anyhow!("the learner thread panicked"),
            _ => anyhow!("the learner thread stopped"),
        }
    }
}

impl TransitionSender {
    /// Hands a transition to the service (an error once the service has stopped).
    pub fn send(&self, s: &[f32], a: &[f32], r: f32, s2: &[f32], done: bool) -> Result<()> {
        self.send_as(s, a, r, s2, done, true)
    }

    /// Hands over a transition that is no step of its own (a mirror image): stored, no updates.
    pub fn send_extra(&self, s: &[f32], a: &[f32], r: f32, s2: &[f32], done: bool) -> Result<()> {
        self.send_as(s, a, r, s2, done, false)
    }

    fn send_as(&self, s: &[f32], a: &[f32], r: f32, s2: &[f32], done: bool, step: bool) -> Result<()> {
        let msg = ToLearner::Transition { s: s.to_vec(), a: a.to_vec(), r, s2: s2.to_vec(), done, step, robot: self.1 };
        self.0.send(msg).map_err(|_| anyhow!("the learner service has stopped"))
    }
}

impl PolicySnapshots {
    /// Takes the newest policy if there is one (never waits for the learner); returns its version
    /// (the number of actor updates behind it).
    pub fn refresh(&mut self) -> u64 {
        if let Ok(shared) = self.board.try_lock()
            && shared.0 > self.local.0
        {
            self.local = shared.clone();
        }
        self.local.0
    }

    /// The newest policy (never waits for the learner).
    pub fn newest(&mut self) -> &Actor {
        self.refresh();
        &self.local.1
    }

    pub fn device(&self) -> &Device {
        &self.device
    }

    /// The deterministic action of the newest policy for `state`.
    pub fn act(&mut self, state: &[f32]) -> Vec<f32> {
        self.refresh();
        td3::act(&self.local.1, state, &self.device)
    }
}

/// The learner service as the training loop's learner (`run.schedule = "concurrent"`).
pub(crate) struct Concurrent {
    service: LearnerService,
    sender: TransitionSender,
    policy: PolicySnapshots,
}

impl Concurrent {
    pub(crate) fn new(learner: SyncLearner) -> Self {
        Self::with_tally(learner, Vec::new())
    }

    /// With the transitions received per robot before (a resumed fleet run's).
    pub(crate) fn with_tally(learner: SyncLearner, tally: Vec<u64>) -> Self {
        let service = LearnerService::from_learner(learner, tally);
        Self { sender: service.sender(), policy: service.snapshots(), service }
    }

    pub(crate) fn service(&self) -> &LearnerService {
        &self.service
    }

    /// Why the learner thread stopped, where it has (with an error, or a panic).
    pub(crate) fn failure(&mut self) -> Option<anyhow::Error> {
        self.service.handle.as_ref().is_some_and(JoinHandle::is_finished).then(|| self.service.join_error())
    }
}

impl Learner for Concurrent {
    fn act(&mut self, state: &[f32]) -> Vec<f32> {
        self.policy.act(state)
    }

    fn observe(&mut self, s: &[f32], a: &[f32], r: f32, s2: &[f32], done: bool, _step: u64) -> Result<()> {
        self.sender.send(s, a, r, s2, done).map_err(|_| self.service.join_error())
    }

    fn store(&mut self, s: &[f32], a: &[f32], r: f32, s2: &[f32], done: bool) -> Result<()> {
        self.sender.send_extra(s, a, r, s2, done).map_err(|_| self.service.join_error())
    }

    fn save(&mut self, dir: &Path, encoder: &GruEncoder, step: u64, round: Option<&TestRound>) -> Result<()> {
        self.service.save(dir, encoder, step, round)
    }

    fn save_training(&mut self, dir: &Path) -> Result<LearnerState> {
        self.service.save_training(dir)
    }

    fn finish(self: Box<Self>) -> Result<(u64, u64)> {
        self.service.finish_counts()
    }
}

fn learner_thread(mut l: SyncLearner, rx: Receiver<ToLearner>, board: Board, tally: Arc<Mutex<Tally>>, made: Arc<std::sync::atomic::AtomicU64>) -> Result<(u64, u64)> {
    let batch = l.config.td3.batch_size;
    let warmup = l.config.run.warmup_steps as u64;
    let mut version = 0u64;
    // Handles one message; false: stop.
    let handle = |msg: ToLearner, l: &mut SyncLearner| -> bool {
        match msg {
            ToLearner::Transition { s, a, r, s2, done, step: false, .. } => l.replay.push(&s, &a, r, &s2, done),
            ToLearner::Transition { s, a, r, s2, done, step: true, robot } => {
                l.replay.push(&s, &a, r, &s2, done);
                l.received += 1;
                if let Ok(mut t) = tally.lock() {
                    let i = robot as usize;
                    if t.live.len() <= i {
                        t.live.resize(i + 1, 0);
                    }
                    t.live[i] += 1;
                }
                if l.received >= warmup && l.replay.len() >= batch {
                    l.credit += l.config.run.updates_per_step;
                }
            }
            ToLearner::SaveTraining { dir, reply } => {
                let _ = reply.send(l.save_training(&dir));
            }
            ToLearner::Save { dir, encoder_path, step, round, reply } => {
                // Plain TD3 (encoder.hidden = 0) has no encoder file to move.
                let file = encoder_path.exists().then_some(encoder_path.as_path());
                let saved = save_checkpoint(&l.td3, &empty_encoder(), &dir, step, round.as_ref(), file);
                let _ = reply.send(saved);
            }
            ToLearner::Stop => return false,
        }
        true
    };
    loop {
        // Take everything that has arrived; block only when there is no update to do.
        loop {
            let msg = if l.credit >= 1.0 {
                match rx.try_recv() {
                    Ok(m) => m,
                    Err(TryRecvError::Empty) => break,
                    Err(TryRecvError::Disconnected) => return finish_thread(l),
                }
            } else {
                match rx.recv() {
                    Ok(m) => m,
                    Err(_) => return finish_thread(l),
                }
            };
            if !handle(msg, &mut l) {
                return finish_thread(l);
            }
        }
        let stats = l.update(l.received)?;
        made.store(l.td3.updates(), std::sync::atomic::Ordering::Relaxed);
        if stats.actor_loss.is_some() {
            version += 1;
            if let Ok(mut shared) = board.lock() {
                *shared = (version, l.td3.policy());
            }
        }
    }
}

fn finish_thread(l: SyncLearner) -> Result<(u64, u64)> {
    Box::new(l).finish()
}

/// The learner thread writes network files only; the real encoder is saved by the control thread.
fn empty_encoder() -> GruEncoder {
    quaid_models::EncoderConfig { hidden: 0 }.init(1, 0, &Device::flex())
}

