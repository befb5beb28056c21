//! Where the trainer meets the twin: the twin configuration of a training file's `[twin]`
//! section, the robot it names, and opening the link that `[link]` picks — the only code that
//! knows both the twin and MQTT. The library (`quaid_learner`) trains over any
//! `quaid_robot::Link` and does not depend on the twin.

use anyhow::{Context, Result};
use quaid_robot::mqtt::{LinkConfig, LinkKind, MqttLink};
use quaid_robot::{Link, RobotConfig};
use quaid_sim::{Twin, TwinConfig};

use quaid_learner::{Member, RobotEnv, TrainConfig};

/// The twin's defaults with the training file's `[twin]` section over them (and its seed).
pub fn twin_config(config: &TrainConfig) -> Result<TwinConfig> {
    let text = toml::to_string(&config.twin).context("re-encoding the [twin] section")?;
    let mut twin = TwinConfig::from_toml_str(&text, "[twin] section of the training configuration", std::env::current_dir()?).map_err(quaid_learner::config::removed_key_hint)?;
    twin.seed = config.seed;
    Ok(twin)
}

/// Resolves a training configuration for its run: the twin's settings in full in `[twin]` (not
/// just the file's overrides), the gait's lengths as used (those derived from the legs too).
/// Returns the twin's configuration to build it from.
pub fn resolve(config: &mut TrainConfig) -> Result<TwinConfig> {
    let twin = twin_config(config)?;
    config.twin = toml::Table::try_from(&twin).context("re-encoding the twin configuration")?;
    if config.action.mode == quaid_learner::config::ActionMode::Gait {
        config.gait = config.gait.for_robot(&robot_config(config)?)?;
    }
    Ok(twin)
}

/// The robot's configuration (calibration, legs): the one `[twin.robot] config` names, else the
/// builtin; legs it leaves out are measured from its URDF. The gait-prior mode needs it on
/// hardware too.
pub fn robot_config(config: &TrainConfig) -> Result<RobotConfig> {
    Ok(twin_config(config)?.robot_model()?.config)
}

/// The environment over the link `[link]` picks (the in-process twin built from `twin`, or the
/// robot over MQTT), for the robot the configuration names.
pub fn open_env(config: &TrainConfig, twin: TwinConfig) -> Result<RobotEnv> {
    let link = open_link(&config.link, twin).context("opening the link to the robot")?;
    RobotEnv::new(link, config, &robot_config(config)?, config.link.telemetry_timeout())
}

/// Opens the link `[link]` picks: the in-process twin built from `twin`, or an MQTT connection
/// to the robot (then `twin` is not used: the robot is wherever the broker says).
pub fn open_link(link: &LinkConfig, twin: TwinConfig) -> Result<Box<dyn Link + Send>> {
    Ok(match link.kind {
        LinkKind::InProcess => Box::new(Twin::from_config(twin).context("building the twin")?),
        LinkKind::Mqtt => Box::new(MqttLink::connect(&link.broker_config()?, &link.robot)?),
    })
}

/// A fleet's robots (`[link] robots`), each its own environment: robot `i` of the list has the
/// run's seed + i (its heading draws, and the twin of an in-process one). A robot whose link
/// goes down is parked by the fleet at once, so each robot's own outage limit is 0.
pub fn open_fleet(config: &TrainConfig, stop: &std::sync::Arc<std::sync::atomic::AtomicBool>) -> Result<Vec<Member>> {
    config.link.fleet()
        .into_iter()
        .enumerate()
        .map(|(i, (name, simulated))| {
            let mut one = config.clone();
            one.seed = config.seed.wrapping_add(i as u64);
            one.link = config.link.for_robot(&name);
            one.link.outage_limit_s = 0.0;
            let mut env = open_env(&one, twin_config(&one)?).with_context(|| format!("robot `{name}`"))?;
            env.stop_on(stop.clone());
            Ok(Member { name, simulated, env: Box::new(env) })
        })
        .collect()
}
