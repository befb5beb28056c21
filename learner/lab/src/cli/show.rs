//! What the commands print: counts and test rounds in words.

use quaid_learner::record::metric;

/// "1 step", "2 steps".
pub fn count(n: impl Into<u64>, what: &str) -> String {
    let n = n.into();
    if n == 1 { format!("1 {what}") } else { format!("{n} {what}s") }
}

/// A test round in one line: return, distance, |yaw error|, interventions by kind.
pub fn describe(r: &quaid_learner::TestRound) -> String {
    let get = |n: &str| metric(r, n);
    format!(
        "return {:.2}, distance along the heading {:.3} m, mean |yaw error| {:.1}°, interventions {:.2} (falls {:.2}, stuck {:.2}, exits {:.2})",
        r.mean_return,
        get("distance_m"),
        get("yaw_error_abs_rad").to_degrees(),
        get("interventions"),
        get("falls"),
        get("stuck"),
        get("exits")
    )
}
