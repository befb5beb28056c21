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
    // Runs until Ctrl-C or SIGTERM: it then publishes its offline status itself and
    // disconnects (a crash leaves that to the broker's last will).
    let stop = stop_on_signals()?;
    if args.robots == 1 {
        let twin = Twin::from_config(config).context("building the twin")?;
        eprintln!("quaid twin: robot `{}` on {} ({:?} clock); stop with Ctrl-C", link.robot, link.broker, clock);
        device::run(twin, &broker, &link.robot, clock, &stop)?;
        eprintln!("quaid twin: stopped, offline status published");
        return Ok(());
    }
    // Several robots, one thread each: robot i with the seed + i − 1.
    let ids: Vec<String> = (1..=args.robots).map(|i| format!("{}-{i}", link.robot)).collect();
    let twins = ids
        .iter()
        .enumerate()
        .map(|(i, id)| {
            let config = TwinConfig { seed: config.seed.wrapping_add(i as u64), ..config.clone() };
            Twin::from_config(config).with_context(|| format!("building the twin of robot `{id}`"))
        })
        .collect::<Result<Vec<_>>>()?;
    eprintln!("quaid twin: robots {} on {} ({:?} clock); train them with --robots {}; stop with Ctrl-C", ids.join(", "), link.broker, clock, ids.join(","));
    let (broker, stop) = (&broker, &*stop);
    let failures: Vec<String> = std::thread::scope(|scope| {
        let handles: Vec<_> = ids.iter().zip(twins).map(|(id, twin)| (id, scope.spawn(move || {
            let served = device::run(twin, broker, id, clock, stop);
            if let Err(e) = &served {
                eprintln!("quaid twin: robot `{id}` stopped: {e}");
            }
            served
        }))).collect();
        handles
            .into_iter()
            .filter_map(|(id, h)| match h.join() {
                Ok(Ok(_)) => None,
                Ok(Err(e)) => Some(format!("robot `{id}`: {e}")),
                Err(_) => Some(format!("robot `{id}`: its thread panicked")),
            })
            .collect()
    });
    anyhow::ensure!(failures.is_empty(), "quaid twin: {}", failures.join("; "));
    eprintln!("quaid twin: stopped, offline status published for every robot");
    Ok(())
}
