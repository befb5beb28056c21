//! A recording (`quaid record`): the commands sent to a robot, and what its telemetry and the
//! motion-capture system answered, control period by control period, for fitting the twin.
//!
//! JSON Lines: a header, one line per control period, and a footer saying how it ended (a
//! recording cut short has none; it reads, and says so). Times are the robot's clock
//! (telemetry `t_us`) and the mocap system's (its frames' `t_us`), microseconds.

use std::io::{BufRead, Write};
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::{Intervention, MocapPose, ServoCommand, Telemetry};

/// What identifies the file's kind and its layout.
pub const RECORDING_FORMAT: &str = "quaid-recording";
pub const RECORDING_VERSION: u32 = 1;
/// The units this version writes, by field; a file claiming others is refused.
pub const RECORDING_UNITS: [(&str, &str); 5] = [
    ("targets", "normalized"),
    ("positions", "normalized"),
    ("current_a", "A"),
    ("t_us", "us"),
    ("position_m", "m"),
];

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub format: String,
    pub version: u32,
    /// The robot configuration's name, and its servos' names in command order.
    pub robot: String,
    pub joints: Vec<String>,
    pub control_period_s: f64,
    /// "twin" (in-process) or "mqtt" (the twin or the hardware over the broker).
    pub link: String,
    pub units: std::collections::BTreeMap<String, String>,
    /// The segments of the excitation script, in order.
    pub segments: Vec<SegmentInfo>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SegmentInfo {
    pub name: String,
    /// Control periods standing still at its start.
    pub rest_steps: usize,
}

/// One control period: the command sent, the telemetry that answered it, the newest mocap frame
/// that arrived with it (none: every frame of the period was lost) and any interventions.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Row {
    pub segment: usize,
    pub cmd: ServoCommand,
    pub telemetry: Telemetry,
    pub mocap: Option<MocapPose>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub events: Vec<Intervention>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Footer {
    pub rows: usize,
    /// Why the recording stopped before the script's end (none: it ran to the end).
    pub stopped: Option<String>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Recording {
    pub header: Header,
    pub rows: Vec<Row>,
    /// None: the file ends without a footer (the recorder was killed).
    pub footer: Option<Footer>,
}

#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("cannot read the recording {path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{path}: {message}")]
    Invalid { path: String, message: String },
}

#[derive(Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
enum Line {
    Header(Header),
    Row(Box<Row>),
    Footer(Footer),
}

impl Header {
    pub fn new(robot: &crate::RobotConfig, control_period_s: f64, link: &str, segments: Vec<SegmentInfo>) -> Self {
        Self {
            format: RECORDING_FORMAT.into(),
            version: RECORDING_VERSION,
            robot: robot.name.clone(),
            joints: robot.joints.iter().map(|j| j.name.clone()).collect(),
            control_period_s,
            link: link.into(),
            units: RECORDING_UNITS.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect(),
            segments,
        }
    }
}

/// Writes a recording line by line, flushing each, so that whatever happens, what was recorded
/// is on disk.
pub struct Writer<W: Write> {
    out: W,
    rows: usize,
}

impl<W: Write> Writer<W> {
    pub fn new(mut out: W, header: &Header) -> std::io::Result<Self> {
        write_line(&mut out, &Line::Header(header.clone()))?;
        Ok(Self { out, rows: 0 })
    }

    pub fn row(&mut self, row: &Row) -> std::io::Result<()> {
        self.rows += 1;
        write_line(&mut self.out, &Line::Row(Box::new(row.clone())))
    }

    pub fn finish(mut self, stopped: Option<String>) -> std::io::Result<()> {
        write_line(&mut self.out, &Line::Footer(Footer { rows: self.rows, stopped }))
    }
}

fn write_line<W: Write>(out: &mut W, line: &Line) -> std::io::Result<()> {
    serde_json::to_writer(&mut *out, line)?;
    out.write_all(b"\n")?;
    out.flush()
}

impl Recording {
    /// Reads and checks a recording: its kind, version and units, and that every line parses
    /// with finite numbers (the error names the line).
    pub fn read(path: &Path) -> Result<Self, RecordingError> {
        let shown = path.display().to_string();
        let file = std::fs::File::open(path).map_err(|source| RecordingError::Io { path: shown.clone(), source })?;
        Self::parse(std::io::BufReader::new(file), &shown)
    }

    pub fn parse(reader: impl BufRead, path: &str) -> Result<Self, RecordingError> {
        let invalid = |message: String| RecordingError::Invalid { path: path.to_string(), message };
        let (mut header, mut rows, mut footer) = (None, Vec::new(), None);
        for (n, line) in reader.lines().enumerate() {
            let line = line.map_err(|source| RecordingError::Io { path: path.to_string(), source })?;
            if line.trim().is_empty() {
                continue;
            }
            let parsed: Line = serde_json::from_str(&line).map_err(|e| {
                invalid(if n == 0 { format!("not a quaid recording (its first line: {e})") } else { format!("line {}: {e}", n + 1) })
            })?;
            match (parsed, &header) {
                (Line::Header(h), None) => {
                    check_header(&h).map_err(invalid)?;
                    header = Some(h);
                }
                (_, None) => return Err(invalid("not a quaid recording: its first line is not a header".into())),
                (Line::Header(_), Some(_)) => return Err(invalid(format!("line {}: a second header", n + 1))),
                (Line::Row(_) | Line::Footer(_), _) if footer.is_some() => return Err(invalid(format!("line {}: after the footer", n + 1))),
                (Line::Row(r), Some(h)) => {
                    check_row(&r, h.segments.len()).map_err(|m| invalid(format!("line {}: {m}", n + 1)))?;
                    rows.push(*r);
                }
                (Line::Footer(f), _) => footer = Some(f),
            }
        }
        let header = header.ok_or_else(|| invalid("empty: no header".into()))?;
        Ok(Self { header, rows, footer })
    }
}

fn check_header(h: &Header) -> Result<(), String> {
    if h.format != RECORDING_FORMAT {
        return Err(format!("format `{}` is not `{RECORDING_FORMAT}`", h.format));
    }
    if h.version != RECORDING_VERSION {
        return Err(format!("version {} of the recording format; this quaid reads version {RECORDING_VERSION}", h.version));
    }
    for (field, unit) in RECORDING_UNITS {
        match h.units.get(field) {
            Some(u) if u == unit => {}
            Some(u) => return Err(format!("units do not match: `{field}` in {u}, expected {unit}")),
            None => return Err(format!("units do not match: no unit for `{field}` (expected {unit})")),
        }
    }
    if !(h.control_period_s.is_finite() && h.control_period_s > 0.0) {
        return Err(format!("control_period_s = {} is not a positive number", h.control_period_s));
    }
    Ok(())
}

fn check_row(r: &Row, segments: usize) -> Result<(), String> {
    if r.segment >= segments {
        return Err(format!("segment {} of a script with {segments}", r.segment));
    }
    let t = &r.telemetry;
    let finite = |name: &str, v: &[f32]| v.iter().all(|x| x.is_finite()).then_some(()).ok_or_else(|| format!("{name} is not finite: {v:?}"));
    finite("cmd.targets", &r.cmd.targets)?;
    finite("telemetry.positions", &t.positions)?;
    finite("telemetry.current_a", &t.current_a)?;
    if let Some(m) = &r.mocap {
        finite("mocap.position_m", &m.position_m)?;
        finite("mocap.quat_wxyz", &m.quat_wxyz)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::NUM_SERVOS;

    fn row(segment: usize, seq: u64) -> Row {
        Row {
            segment,
            cmd: ServoCommand { seq, t_us: seq * 50_000, targets: [0.0; NUM_SERVOS] },
            telemetry: Telemetry { seq, t_us: seq * 50_000, positions: [0.01; NUM_SERVOS], current_a: [0.1; NUM_SERVOS], last_cmd_seq: seq, frame_wait_us: None, supply_v: None, imu: None, range: None },
            mocap: Some(MocapPose { seq, t_us: seq * 50_000, position_m: [0.0, 0.0, 0.1], quat_wxyz: [1.0, 0.0, 0.0, 0.0] }),
            events: Vec::new(),
        }
    }

    fn written(rows: &[Row], footer: bool) -> Vec<u8> {
        let header = Header::new(&crate::RobotConfig::builtin(), 0.05, "twin", vec![SegmentInfo { name: "a".into(), rest_steps: 2 }]);
        let mut buf = Vec::new();
        let mut w = Writer::new(&mut buf, &header).unwrap();
        for r in rows {
            w.row(r).unwrap();
        }
        if footer {
            w.finish(None).unwrap();
        }
        buf
    }

    #[test]
    fn a_recording_reads_back_as_written() {
        let rows = vec![row(0, 1), row(0, 2)];
        let rec = Recording::parse(&written(&rows, true)[..], "mem").unwrap();
        assert_eq!(rec.rows, rows);
        assert_eq!(rec.footer, Some(Footer { rows: 2, stopped: None }));
        assert_eq!(Recording::parse(&written(&rows, false)[..], "mem").unwrap().footer, None);
    }

    #[test]
    fn bad_files_are_named() {
        let err = |bytes: &[u8]| Recording::parse(bytes, "mem").unwrap_err().to_string();
        assert!(err(b"{\"seq\":1}\n").contains("not a quaid recording"));
        let text = String::from_utf8(written(&[row(0, 1)], true)).unwrap();
        assert!(err(text.replace("\"A\"", "\"mA\"").as_bytes()).contains("units do not match: `current_a` in mA"));
        assert!(err(text.replace("\"version\":1", "\"version\":7").as_bytes()).contains("version 7"));
        let broken = text.replacen("0.01,", "\"x\",", 1);
        assert!(err(broken.as_bytes()).contains("line 2"), "{}", err(broken.as_bytes()));
        let mut bad = row(0, 2);
        bad.telemetry.current_a[3] = f32::NAN;
        let line = serde_json::to_string(&Line::Row(Box::new(bad))).unwrap();
        let with_nan = format!("{}{line}\n", String::from_utf8(written(&[row(0, 1)], false)).unwrap());
        // serde_json writes NaN as null, which does not read back as a number: named by line.
        assert!(err(with_nan.as_bytes()).contains("line 3"), "{}", err(with_nan.as_bytes()));
    }
}
