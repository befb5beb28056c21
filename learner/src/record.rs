//! What episodes and test rounds leave behind: one episode's record (a row of `episodes.csv`),
//! a test round's means (a row of `tests.csv`, and what checkpoints and summaries name).

use serde::Serialize;

/// One episode's record, as `episodes.csv` has it.
#[derive(Clone, Debug, Serialize)]
pub struct EpisodeRecord {
    pub kind: &'static str,
    pub episode: usize,
    pub start_step: u64,
    pub steps: usize,
    pub ret: f64,
    /// Aggregated metrics in `Environment::metrics` order.
    pub metrics: Vec<f64>,
    /// The heading offset from the yaw at the episode's start, degrees (NaN when the
    /// environment does not say).
    pub heading_offset_deg: f64,
    /// The fleet's robot that ran it (none in a one-robot run): `robot` and `source` columns.
    pub robot: Option<RobotTag>,
}

/// Which of a fleet's robots, and whether a twin or hardware.
#[derive(Clone, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct RobotTag {
    pub name: String,
    pub simulated: bool,
}

impl RobotTag {
    /// The `source` column: `twin` or `hardware`.
    pub fn source(&self) -> &'static str {
        if self.simulated { "twin" } else { "hardware" }
    }
}

#[derive(Clone, Debug, Serialize, serde::Deserialize)]
pub struct TestRound {
    pub after_step: u64,
    pub mean_return: f64,
    /// Mean over the round's episodes of each aggregated metric, by name (a JSON object, in
    /// column order).
    #[serde(with = "named")]
    pub metrics: Vec<(String, f64)>,
}

/// Named metrics as a JSON object whose keys keep their order (an older list of pairs reads too).
mod named {
    use serde::de::{MapAccess, SeqAccess, Visitor};
    use serde::ser::SerializeMap;
    use serde::{Deserializer, Serializer};

    pub fn serialize<S: Serializer>(metrics: &[(String, f64)], s: S) -> Result<S::Ok, S::Error> {
        let mut map = s.serialize_map(Some(metrics.len()))?;
        for (k, v) in metrics {
            map.serialize_entry(k, v)?;
        }
        map.end()
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<(String, f64)>, D::Error> {
        struct Named;
        impl<'de> Visitor<'de> for Named {
            type Value = Vec<(String, f64)>;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("an object of metric names and numbers")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut m: A) -> Result<Self::Value, A::Error> {
                let mut out = Vec::new();
                while let Some(entry) = m.next_entry()? {
                    out.push(entry);
                }
                Ok(out)
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut s: A) -> Result<Self::Value, A::Error> {
                let mut out = Vec::new();
                while let Some(entry) = s.next_element()? {
                    out.push(entry);
                }
                Ok(out)
            }
        }
        // Binary encodings (a resumable checkpoint's postcard) are not self-describing.
        if d.is_human_readable() { d.deserialize_any(Named) } else { d.deserialize_map(Named) }
    }
}

pub(crate) fn mean_round(step: u64, records: &[EpisodeRecord], names: &[&str]) -> TestRound {
    let n = records.len() as f64;
    TestRound {
        after_step: step,
        mean_return: records.iter().map(|r| r.ret).sum::<f64>() / n,
        metrics: names.iter().enumerate().map(|(i, name)| (name.to_string(), records.iter().map(|r| r.metrics[i]).sum::<f64>() / n)).collect(),
    }
}

/// A metric of a test round by name (NaN when absent).
pub fn metric(r: &TestRound, name: &str) -> f64 {
    r.metrics.iter().find(|(n, _)| n == name).map_or(f64::NAN, |(_, v)| *v)
}
