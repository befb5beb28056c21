//! `quaid twin`: the twin as a networked robot over MQTT.

use anyhow::{Context, Result};
use quaid_robot::mqtt::{LinkConfig, LinkKind, TlsFiles};
use quaid_sim::device::{self, Clock};
use quaid_sim::{Twin, TwinConfig};

use super::args::{ClockArg, TwinArgs};
use super::signals::stop_on_signals;

pub fn twin(args: TwinArgs) -> Result<()> {
    let mut config = match &args.config {
        Some(path) => TwinConfig::load(path)?,
        None => TwinConfig::default(),
    };
    if let Some(seed) = args.seed {
        config.seed = seed;
    }
    let link = LinkConfig {
        kind: LinkKind::Mqtt,
        broker: args.broker,
        robot: args.robot,
        username: args.username,
        password_env: args.password_env,
        tls: TlsFiles { ca: args.ca, cert: args.cert, key: args.key },
        ..LinkConfig::default()
    };
    let broker = link.broker_config()?;
    let clock = match args.clock {
        ClockArg::Lockstep => Clock::Lockstep,
        ClockArg::Realtime => Clock::Realtime,
    };
    let twin = Twin::from_config(config).context("building the twin")?;
    eprintln!("quaid twin: robot `{}` on {} ({:?} clock); stop with Ctrl-C", link.robot, link.broker, clock);
    // Runs until Ctrl-C or SIGTERM: it then publishes its offline status itself and
    // disconnects (a crash leaves that to the broker's last will).
    let stop = stop_on_signals()?;
    device::run(twin, &broker, &link.robot, clock, &stop)?;
    eprintln!("quaid twin: stopped, offline status published");
    Ok(())
}
