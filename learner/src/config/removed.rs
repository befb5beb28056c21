//! Keys that configurations had and no longer have (README "Removed switches"): a run folder
//! saved before still names them, and an "unknown field" error naming one says it was removed
//! and how to drop it from a saved configuration.

/// The keys removed.
const REMOVED_KEYS: [&str; 12] = [
    "warmup_sigma", "turn_noise_hold_steps", "clock_hz", "range", "adam_epsilon", "queue",
    "wall_height_m", "reset", "reset_yaw", "reset_margin_m", "stuck_enabled", "ramp_s",
];

/// The removed key an "unknown field" error names, if it names one.
fn removed_key(message: &str) -> Option<&'static str> {
    REMOVED_KEYS.iter().copied().find(|k| message.contains(&format!("unknown field `{k}`")))
}

/// What to do about a removed key in a configuration.
fn removed_key_advice(key: &str) -> String {
    format!("`{key}` was removed (README \"Removed switches\"): delete its line, or run learner/scripts/drop-removed-keys.py on the file")
}

/// An error naming a key that was removed says so, and how to drop it from a saved
/// configuration (a training file's, or its `[twin]` section as the twin reads it).
pub fn removed_key_hint<E: std::error::Error + Send + Sync + 'static>(e: E) -> anyhow::Error {
    match removed_key(&e.to_string()) {
        Some(key) => anyhow::Error::from(e).context(removed_key_advice(key)),
        None => e.into(),
    }
}
