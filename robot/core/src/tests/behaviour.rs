//! The robot's behaviour (PROTOCOL.md, "Servo command", "Streams", "E-stop", "Status",
//! "Robot-side safety"), through [`Device`] with explicit times.

use crate::{Config, Device, Drive, Refusal, RejectKind, RobotState, SafeMode, WatchdogState};

const MS: u64 = 1000;

fn cmd(epoch: u64, seq: u64, t_us: u64, u: f32) -> Vec<u8> {
    format!(r#"{{"v":2,"epoch":{epoch},"seq":{seq},"t_us":{t_us},"targets":[{u},0,0,0,0,0,0,0]}}"#).into_bytes()
}

fn estop(epoch: Option<u64>, seq: u64, engaged: bool) -> Vec<u8> {
    match epoch {
        Some(e) => format!(r#"{{"v":2,"epoch":{e},"seq":{seq},"t_us":0,"engaged":{engaged}}}"#),
        None => format!(r#"{{"v":2,"seq":{seq},"t_us":0,"engaged":{engaged}}}"#),
    }
    .into_bytes()
}

fn device(watchdog: SafeMode, estop: SafeMode) -> Device {
    Device::new(Config { watchdog, estop, ..Config::default() })
}

#[test]
fn servo_command_a_refused_command_applies_none_of_it_and_bad_input_never_stops_the_robot() {
    let mut d = Device::new(Config::default());
    assert_eq!(d.drive(), Drive::Stand);
    d.command(&cmd(1, 1, 0, 0.5), 0).unwrap();
    for bad in [&br#"{"v":2,"epoch":1,"seq":2,"t_us":0,"targets":[1,1,1,1,1,1,1,7]}"#[..], b"{", br#"{"v":2,"epoch":1,"seq":2,"t_us":0,"targets":[1]}"#] {
        assert!(matches!(d.command(bad, MS), Err(Refusal::Rejected(_))));
        assert_eq!(d.drive(), Drive::Targets([0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
    }
    let r = d.status().rejected;
    assert_eq!((r.out_of_range, r.malformed, r.wrong_length, r.total()), (1, 1, 1, 3));
    // The robot goes on: the next good command is applied.
    assert_eq!(d.command(&cmd(1, 2, 2 * MS, -0.5), 2 * MS).unwrap().targets[0], -0.5);
    assert_eq!(d.status().commands.applied, 2);
}

#[test]
fn servo_command_a_duplicated_or_reordered_command_is_dropped_as_out_of_order() {
    let mut d = Device::new(Config::default());
    d.command(&cmd(1, 5, 0, 0.0), 0).unwrap();
    assert_eq!(d.command(&cmd(1, 5, 0, 0.1), 0), Err(Refusal::OutOfOrder));
    assert_eq!(d.command(&cmd(1, 4, 0, 0.1), 0), Err(Refusal::OutOfOrder));
    assert_eq!((d.status().commands.out_of_order, d.last_cmd_seq()), (2, 5));
}

#[test]
fn servo_command_a_command_later_than_stale_ms_behind_the_quickest_is_stale() {
    let mut d = Device::new(Config::default());
    // The trainer's clock is 5 s ahead; the quickest delivery 2 ms.
    d.command(&cmd(1, 1, 5_000 * MS, 0.0), 2 * MS).unwrap();
    d.command(&cmd(1, 2, 5_050 * MS, 0.0), 52 * MS).unwrap();
    // 101 ms later than the quickest: stale; 100 ms: not.
    assert_eq!(d.command(&cmd(1, 3, 5_100 * MS, 0.0), 203 * MS), Err(Refusal::Stale));
    d.command(&cmd(1, 4, 5_150 * MS, 0.0), 252 * MS).unwrap();
    assert_eq!(d.status().commands.stale, 1);
    // A new trainer (epoch) has another clock: its first command sets its own offset.
    d.command(&cmd(2, 1, 0, 0.0), 300 * MS).unwrap();
    d.command(&cmd(2, 2, 50 * MS, 0.0), 350 * MS).unwrap();
}

#[test]
fn servo_command_a_trainer_that_released_before_its_first_command_is_timed_by_its_own_clock() {
    let mut d = Device::new(Config::default());
    // The first trainer's clock is 9 s ahead of the robot's.
    d.command(&cmd(1, 1, 9_000 * MS, 0.0), 0).unwrap();
    // A new trainer, its clock at the robot's, releases an e-stop first (binding its epoch) ...
    d.estop(&estop(Some(2), 1, true)).unwrap();
    d.estop(&estop(Some(2), 2, false)).unwrap();
    // ... then commands: measured against its own clock, not the old trainer's 9 s offset.
    d.command(&cmd(2, 1, 100 * MS, 0.0), 100 * MS).unwrap();
    d.command(&cmd(2, 2, 150 * MS, 0.0), 150 * MS).unwrap();
    assert_eq!(d.status().commands.stale, 0);
}

#[test]
fn twin_in_lockstep_checks_seq_only_and_a_limp_watchdog_is_reported_but_leaves_the_servos() {
    let mut d = Device::new(Config { lockstep: true, watchdog: SafeMode::Limp, ..Config::default() });
    d.command(&cmd(1, 1, 0, 0.3), 0).unwrap();
    d.command(&cmd(1, 2, 0, 0.3), 10_000 * MS).unwrap();
    assert!(d.poll(10_250 * MS));
    assert_eq!(d.status().watchdog, WatchdogState::Limp);
    assert!(!d.limp());
    assert_eq!(d.drive(), Drive::Targets([0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
}

#[test]
fn streams_rule_2_commands_of_another_epoch_are_wrong_epoch_and_counted() {
    let mut d = Device::new(Config::default());
    d.command(&cmd(1, 1, 0, 0.0), 0).unwrap();
    d.command(&cmd(2, 1, 0, 0.0), 0).unwrap();
    assert_eq!(d.command(&cmd(1, 2, 0, 0.0), 0), Err(Refusal::WrongEpoch));
    assert_eq!(d.status().commands.wrong_epoch, 1);
}

#[test]
fn e_stop_while_engaged_every_command_is_refused_binds_nothing_and_the_servos_go_limp() {
    let mut d = device(SafeMode::Hold, SafeMode::Limp);
    d.command(&cmd(1, 1, 0, 0.2), 0).unwrap();
    assert_eq!(d.estop(&estop(None, 1, true)), Ok(true));
    assert_eq!((d.drive(), d.status().state), (Drive::Limp, RobotState::Estopped));
    assert_eq!(d.command(&cmd(1, 2, 0, 0.0), 10 * MS), Err(Refusal::Estopped));
    // A command of a new epoch binds nothing while engaged: that epoch may still release.
    assert_eq!(d.command(&cmd(9, 1, 0, 0.0), 10 * MS), Err(Refusal::Estopped));
    assert_eq!(d.estop(&estop(Some(9), 2, false)), Ok(false));
    assert_eq!((d.status().state, d.status().commands.estopped), (RobotState::Online, 2));
    d.command(&cmd(9, 1, 0, 0.0), 20 * MS).unwrap();
}

#[test]
fn e_stop_holds_when_configured_so_and_a_refused_release_is_counted() {
    let mut d = device(SafeMode::Hold, SafeMode::Hold);
    d.command(&cmd(1, 1, 0, 0.2), 0).unwrap();
    d.estop(&estop(Some(1), 5, true)).unwrap();
    assert_eq!(d.drive(), Drive::Targets([0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
    assert_eq!(d.estop(&estop(None, 6, false)), Err(Refusal::ReleaseRefused));
    assert_eq!(d.estop(&estop(Some(1), 5, false)), Err(Refusal::ReleaseRefused));
    assert!(d.estopped());
    assert_eq!(d.status().commands.releases_refused, 2);
    assert_eq!(d.estop(b"{}"), Err(Refusal::Rejected(crate::Rejected { kind: RejectKind::WrongVersion, detail: crate::Detail::Version })));
}

#[test]
fn watchdog_trips_after_watchdog_ms_holds_then_the_next_command_resumes() {
    let mut d = device(SafeMode::Hold, SafeMode::Limp);
    // Never commanded: not armed, the robot keeps its standing pose.
    assert!(!d.poll(10_000 * MS));
    d.command(&cmd(1, 1, 0, 0.4), 10_000 * MS).unwrap();
    assert!(!d.poll(10_249 * MS));
    assert!(d.poll(10_250 * MS));
    assert!(!d.poll(10_300 * MS), "one trip per silence");
    let s = d.status();
    assert_eq!((s.watchdog, s.commands.watchdog_trips, s.watchdog_tripped_us, s.last_command_us), (WatchdogState::Hold, 1, 10_250 * MS, 10_000 * MS));
    assert_eq!(d.drive(), Drive::Targets([0.4, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
    d.command(&cmd(1, 2, 400 * MS, 0.1), 10_400 * MS).unwrap();
    assert_eq!(d.status().watchdog, WatchdogState::Ok);
}

#[test]
fn watchdog_limp_turns_the_pulses_off_and_the_next_command_resumes() {
    let mut d = device(SafeMode::Limp, SafeMode::Limp);
    d.command(&cmd(1, 1, 0, 0.4), 0).unwrap();
    assert!(d.poll(250 * MS));
    assert_eq!((d.drive(), d.limp()), (Drive::Limp, true));
    d.command(&cmd(1, 2, 300 * MS, 0.1), 300 * MS).unwrap();
    assert_eq!(d.drive(), Drive::Targets([0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
}

#[test]
fn status_on_change_at_most_every_20_ms_and_at_least_every_status_period() {
    let mut d = Device::new(Config::default());
    assert!(d.status_due(0), "the first at once");
    assert_eq!(d.next_status(0, 0).seq, 1);
    assert!(!d.status_due(500 * MS));
    assert!(d.status_due(1000 * MS), "the period");
    d.next_status(1000 * MS, 0);
    let _ = d.command(b"junk", 1001 * MS);
    assert!(!d.status_due(1019 * MS));
    assert!(d.status_due(1020 * MS), "a counter changed");
    let s = d.next_status(1020 * MS, 3);
    assert_eq!((s.seq, s.t_us, s.rejected.malformed, s.commands.queue_dropped), (3, 1020 * MS, 1, 3));
    assert!(!d.status_due(1050 * MS));
    d.shut_down();
    assert_eq!(d.next_status(1051 * MS, 3).state, RobotState::Offline);
}

#[test]
fn telemetry_seq_counts_from_1_and_last_cmd_seq_acknowledges_the_last_applied_command() {
    let mut d = Device::new(Config::default());
    let t = d.next_telemetry(5, [0.0; 8], [0.0; 8], None, None);
    assert_eq!((t.seq, t.t_us, t.last_cmd_seq), (1, 5, 0));
    d.command(&cmd(1, 42, 0, 0.0), 0).unwrap();
    let _ = d.command(&cmd(1, 43, 0, 9.0), 0);
    assert_eq!(d.next_telemetry(6, [0.0; 8], [0.0; 8], None, None).last_cmd_seq, 42);
}

#[test]
fn robot_side_safety_each_kind_of_refusal_is_logged_once() {
    let mut d = Device::new(Config::default());
    let r = d.command(b"{", 0).unwrap_err();
    assert!(d.first_of_its_kind(&r));
    let r = d.command(b"{", 0).unwrap_err();
    assert!(!d.first_of_its_kind(&r));
    assert_eq!(r.counter(), "malformed");
}
