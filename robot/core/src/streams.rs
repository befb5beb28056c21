//! The stream rules of robot/PROTOCOL.md ("Streams"): which trainer stream (epoch) the robot is
//! bound to, and the `seq`s seen in it, so that nothing of an earlier stream is ever applied.

use heapless::Vec;

use crate::{EPOCH_MEMORY, EStop, MAX_SEQ_JUMP};

/// Why a command is not applied by the stream rules.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StreamRefusal {
    /// Of another epoch than the bound one (one bound before, not bound again).
    WrongEpoch,
    /// `seq` not above the last applied one, or more than `MAX_SEQ_JUMP` above it.
    OutOfOrder,
}

/// The bound epoch and what was seen in it.
#[derive(Clone, Debug, Default)]
pub struct Streams {
    /// Epochs bound since boot (the last `EPOCH_MEMORY`), the bound one last.
    bound: Vec<u64, EPOCH_MEMORY>,
    /// `seq` of the last applied command of the bound epoch (0: none yet).
    last_cmd: u64,
    /// Highest e-stop `seq` seen in the bound epoch, engages included.
    last_estop: u64,
    /// Highest engage `seq` per epoch never bound (its first release must be above it).
    engaged_unbound: Vec<(u64, u64), EPOCH_MEMORY>,
}

/// Appends to a ring of `EPOCH_MEMORY`, forgetting the oldest when full.
fn push_ring<T>(ring: &mut Vec<T, EPOCH_MEMORY>, item: T) {
    if ring.is_full() {
        ring.remove(0);
    }
    // Cannot fail: there is room now.
    let _ = ring.push(item);
}

impl Streams {
    /// The bound epoch, if any.
    pub fn current(&self) -> Option<u64> {
        self.bound.last().copied()
    }

    /// `seq` of the last applied command of the bound epoch (0: none yet).
    pub fn last_applied(&self) -> u64 {
        self.last_cmd
    }

    fn bind(&mut self, epoch: u64) {
        push_ring(&mut self.bound, epoch);
        self.last_cmd = 0;
        self.last_estop = self.take_engaged(epoch);
    }

    fn take_engaged(&mut self, epoch: u64) -> u64 {
        match self.engaged_unbound.iter().position(|(e, _)| *e == epoch) {
            Some(i) => self.engaged_unbound.remove(i).1,
            None => 0,
        }
    }

    /// Whether a command may be applied; `Ok(true)`: it started a new stream (bound its epoch).
    /// The caller reports an applied one with [`Streams::applied`].
    pub fn admit(&mut self, epoch: u64, seq: u64) -> Result<bool, StreamRefusal> {
        let new = self.current() != Some(epoch);
        if new {
            if self.bound.contains(&epoch) {
                return Err(StreamRefusal::WrongEpoch);
            }
            self.bind(epoch);
        }
        // Behind the last applied one, or implausibly far ahead of it (a corrupt counter must
        // not push `last_cmd` past every later command).
        if seq <= self.last_cmd || (self.last_cmd > 0 && seq - self.last_cmd > MAX_SEQ_JUMP) {
            return Err(StreamRefusal::OutOfOrder);
        }
        Ok(new)
    }

    /// Records an applied command of the bound stream.
    pub fn applied(&mut self, seq: u64) {
        self.last_cmd = seq;
    }

    /// Whether an e-stop is applied: an engage always, a release only with the bound epoch (or
    /// one never bound, which it binds) and a `seq` above every e-stop `seq` seen in it.
    pub fn estop(&mut self, e: &EStop) -> bool {
        let Some(epoch) = e.epoch else { return e.engaged };
        if self.current() == Some(epoch) {
            let fresh = e.seq > self.last_estop;
            self.last_estop = self.last_estop.max(e.seq);
            return e.engaged || fresh;
        }
        if self.bound.contains(&epoch) {
            return e.engaged;
        }
        let engaged_at = self.take_engaged(epoch);
        if e.engaged || e.seq <= engaged_at {
            push_ring(&mut self.engaged_unbound, (epoch, engaged_at.max(e.seq)));
            return e.engaged;
        }
        self.bind(epoch);
        self.last_estop = e.seq;
        true
    }
}

#[cfg(test)]
mod tests {
    //! Each test is named after the rule of PROTOCOL.md ("Streams") it checks.
    use super::*;
    use crate::MAX_COUNTER;

    fn estop(epoch: Option<u64>, seq: u64, engaged: bool) -> EStop {
        EStop { epoch, seq, t_us: 0, engaged }
    }

    #[test]
    fn streams_rule_3_a_release_with_seq_2_after_an_engage_with_seq_max_is_refused() {
        let mut s = Streams::default();
        assert_eq!(s.admit(7, 1), Ok(true));
        assert!(s.estop(&estop(Some(7), MAX_COUNTER, true)));
        assert!(!s.estop(&estop(Some(7), 2, false)));
        // The same before the epoch is bound: the engage is remembered for its epoch.
        let mut s = Streams::default();
        assert!(s.estop(&estop(Some(8), MAX_COUNTER, true)));
        assert!(!s.estop(&estop(Some(8), 2, false)));
        assert!(!s.estop(&estop(Some(8), 1, false)));
    }

    #[test]
    fn streams_an_old_release_replayed_is_refused() {
        let mut s = Streams::default();
        assert_eq!(s.admit(1, 1), Ok(true));
        assert!(s.estop(&estop(Some(1), 1, true)));
        assert!(s.estop(&estop(Some(1), 2, false)));
        // Replayed in its own epoch: not above the e-stops seen.
        assert!(!s.estop(&estop(Some(1), 2, false)));
        // A new trainer takes over; the old one's release, replayed with a higher seq, is refused.
        assert_eq!(s.admit(2, 1), Ok(true));
        assert!(s.estop(&estop(Some(2), 1, true)));
        assert!(!s.estop(&estop(Some(1), 3, false)));
        assert!(s.estop(&estop(Some(2), 2, false)));
    }

    #[test]
    fn streams_rule_2_an_old_command_stream_replayed_from_seq_1_is_wrong_epoch() {
        let mut s = Streams::default();
        for seq in 1..=5 {
            assert!(s.admit(1, seq).is_ok());
            s.applied(seq);
        }
        assert_eq!(s.admit(2, 1), Ok(true));
        s.applied(1);
        for seq in 1..=5 {
            assert_eq!(s.admit(1, seq), Err(StreamRefusal::WrongEpoch));
        }
        // In the bound epoch, a replayed seq 1 is only out of order.
        assert_eq!(s.admit(2, 1), Err(StreamRefusal::OutOfOrder));
        assert_eq!(s.admit(2, 2), Ok(false));
    }

    #[test]
    fn streams_rule_1_a_new_epoch_binds_at_any_seq_and_the_ring_remembers_sixteen() {
        let mut s = Streams::default();
        // A resumed trainer, or a trainer going on after the robot rebooted: its seq is not 1.
        assert_eq!(s.admit(100, 5001), Ok(true));
        s.applied(5001);
        for epoch in 1..EPOCH_MEMORY as u64 {
            assert_eq!(s.admit(epoch, 1), Ok(true));
        }
        assert_eq!(s.admit(100, 5002), Err(StreamRefusal::WrongEpoch));
        // Sixteen epochs later the first is forgotten (PROTOCOL.md says so).
        assert_eq!(s.admit(16, 1), Ok(true));
        assert_eq!(s.admit(100, 5002), Ok(true));
    }

    #[test]
    fn counters_a_seq_more_than_max_seq_jump_ahead_is_out_of_order() {
        let mut s = Streams::default();
        assert_eq!(s.admit(100, 5001), Ok(true));
        s.applied(5001);
        assert_eq!(s.admit(100, 5001 + MAX_SEQ_JUMP + 1), Err(StreamRefusal::OutOfOrder));
        assert_eq!(s.admit(100, 5001 + MAX_SEQ_JUMP), Ok(false));
        // A duplicate and a reordered one.
        s.applied(5001 + MAX_SEQ_JUMP);
        assert_eq!(s.admit(100, 5001 + MAX_SEQ_JUMP), Err(StreamRefusal::OutOfOrder));
        assert_eq!(s.admit(100, 5002), Err(StreamRefusal::OutOfOrder));
    }

    #[test]
    fn streams_rule_3_an_engage_is_always_applied_and_a_release_without_epoch_never() {
        let mut s = Streams::default();
        assert!(s.estop(&estop(None, 1, true)));
        assert!(!s.estop(&estop(None, 2, false)));
        // An engage of an earlier epoch is applied too (fail-safe); its release is not.
        assert_eq!(s.admit(1, 1), Ok(true));
        assert_eq!(s.admit(2, 1), Ok(true));
        assert!(s.estop(&estop(Some(1), 9, true)));
        assert!(!s.estop(&estop(Some(1), 10, false)));
    }

    #[test]
    fn streams_rule_3_a_trainer_may_release_before_its_first_command() {
        let mut s = Streams::default();
        assert!(s.estop(&estop(Some(3), 1, true)));
        assert!(s.estop(&estop(Some(3), 2, false)));
        assert_eq!(s.current(), Some(3));
        assert_eq!(s.admit(3, 1), Ok(false));
        // The release bound the epoch: nobody binds it again.
        let mut s = Streams::default();
        assert!(s.estop(&estop(Some(4), 1, false)));
        assert_eq!(s.admit(5, 1), Ok(true));
        assert_eq!(s.admit(4, 1), Err(StreamRefusal::WrongEpoch));
    }

    #[test]
    fn streams_rule_3_the_robot_keeps_the_engages_of_sixteen_unbound_epochs() {
        let mut s = Streams::default();
        for epoch in 1..=EPOCH_MEMORY as u64 {
            assert!(s.estop(&estop(Some(epoch), 50, true)));
        }
        assert!(!s.estop(&estop(Some(1), 40, false)));
        // A seventeenth pushes the oldest out; its low release then binds it (the ring's limit).
        assert!(s.estop(&estop(Some(99), 50, true)));
        assert!(!s.estop(&estop(Some(3), 50, false)));
        assert!(s.estop(&estop(Some(2), 40, false)));
    }
}
