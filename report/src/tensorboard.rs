//! A run's CSV files as TensorBoard event files, `RUN_DIR/tb/events.out.tfevents.*`, so a run can
//! be watched with `tensorboard --logdir runs/` (or synced to Weights & Biases) while it trains.
//!
//! The events are made from the run's own files, with no new IPC: `learner.csv` (losses by
//! part, gradient norm, speed, policy lag, training success), `storage.csv` (per target:
//! storage share, cumulative sampling and querying ratios, richness, success rate; the focused
//! target), `eval.csv` (overall and per-target greedy success, goal-state values), each keyed by
//! learner updates, and `run.json` as a text summary. [`EventLog::open`] writes them all into a
//! fresh file (replacing the files an earlier writer of this run made, so nothing is counted
//! twice); [`EventLog::sync`] appends the rows added since.
//!
//! The format is small and written here, with no protobuf code generation: TFRecord framing
//! (length, masked CRC-32C of the length, data, masked CRC-32C of the data) around `Event`
//! messages of TensorFlow's `event.proto` (`wall_time` = 1, `step` = 2, `file_version` = 3,
//! `summary` = 5), whose `Summary.Value`s carry a `tag` (1) and a `simple_value` (2), or for
//! text a `metadata` (9) naming the `text` plugin and a string `tensor` (8).

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use crate::error::{ReportError, io};
use crate::figures::Table;
use crate::tail::Tail;
use proto::run_files::{EVAL_CSV, LEARNER_CSV, STORAGE_CSV};

/// The folder of a run's event files.
pub const TB_DIR: &str = "tb";
/// The start of every event file's name.
const PREFIX: &str = "events.out.tfevents.";

/// Protobuf wire types.
const VARINT: u8 = 0;
const FIXED64: u8 = 1;
const LENGTH: u8 = 2;
const FIXED32: u8 = 5;

fn key(buffer: &mut Vec<u8>, field: u32, wire: u8) {
    varint(buffer, (u64::from(field) << 3) | u64::from(wire));
}

fn varint(buffer: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        buffer.push((v as u8) | 0x80);
        v >>= 7;
    }
    buffer.push(v as u8);
}

fn bytes_field(buffer: &mut Vec<u8>, field: u32, bytes: &[u8]) {
    key(buffer, field, LENGTH);
    varint(buffer, bytes.len() as u64);
    buffer.extend_from_slice(bytes);
}

/// One `Summary.Value`: a scalar, or a text.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// `simple_value`, drawn by TensorBoard's scalars plugin.
    Scalar(String, f32),
    /// A string tensor for TensorBoard's text plugin (Markdown).
    Text(String, String),
}

impl Value {
    fn encode(&self) -> Vec<u8> {
        let mut out = Vec::new();
        match self {
            Value::Scalar(tag, v) => {
                bytes_field(&mut out, 1, tag.as_bytes());
                key(&mut out, 2, FIXED32);
                out.extend_from_slice(&v.to_le_bytes());
            }
            Value::Text(tag, text) => {
                bytes_field(&mut out, 1, tag.as_bytes());
                // SummaryMetadata { plugin_data (1): PluginData { plugin_name (1): "text" } }
                let mut plugin = Vec::new();
                bytes_field(&mut plugin, 1, b"text");
                let mut metadata = Vec::new();
                bytes_field(&mut metadata, 1, &plugin);
                bytes_field(&mut out, 9, &metadata);
                // TensorProto { dtype (1): DT_STRING = 7, tensor_shape (2): {} (a scalar),
                // string_val (8): text }
                let mut tensor = Vec::new();
                key(&mut tensor, 1, VARINT);
                varint(&mut tensor, 7);
                bytes_field(&mut tensor, 2, &[]);
                bytes_field(&mut tensor, 8, text.as_bytes());
                bytes_field(&mut out, 8, &tensor);
            }
        }
        out
    }
}

/// What an `Event` holds besides its time and step.
#[derive(Debug, Clone, PartialEq)]
pub enum What {
    /// The first event of a file: `brain.Event:2`.
    FileVersion,
    /// A summary of values.
    Summary(Vec<Value>),
}

/// An `Event` message.
pub fn event(wall_time: f64, step: i64, what: &What) -> Vec<u8> {
    let mut out = Vec::new();
    key(&mut out, 1, FIXED64);
    out.extend_from_slice(&wall_time.to_le_bytes());
    key(&mut out, 2, VARINT);
    // int64 is a varint of the two's complement; steps here are never negative.
    varint(&mut out, step as u64);
    match what {
        What::FileVersion => bytes_field(&mut out, 3, b"brain.Event:2"),
        What::Summary(values) => {
            let mut summary = Vec::new();
            for v in values {
                bytes_field(&mut summary, 1, &v.encode());
            }
            bytes_field(&mut out, 5, &summary);
        }
    }
    out
}

/// TFRecord's masked CRC-32C.
pub fn masked_crc(data: &[u8]) -> u32 {
    let crc = crc32c::crc32c(data);
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// `data` framed as one TFRecord.
pub fn record(data: &[u8]) -> Vec<u8> {
    let length = (data.len() as u64).to_le_bytes();
    let mut out = Vec::with_capacity(data.len() + 16);
    out.extend_from_slice(&length);
    out.extend_from_slice(&masked_crc(&length).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc(data).to_le_bytes());
    out
}

fn now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or_default()
        .as_secs_f64()
}

/// The scalars of one CSV row: (wall time, step, values), or `None` for a row without a step.
type Rows = Vec<(f64, i64, Vec<Value>)>;

fn finite(tag: String, v: f64) -> Option<Value> {
    v.is_finite().then_some(Value::Scalar(tag, v as f32))
}

/// Column `name` of `row`, NaN when it is missing or empty.
fn cell(table: &Table, row: &[String], name: &str) -> f64 {
    table
        .column(name)
        .map_or(f64::NAN, |c| Table::number(row, c))
}

fn learner_events(table: &Table, from: usize) -> Rows {
    const SCALARS: [(&str, &str); 20] = [
        ("losses/total", "loss_total"),
        ("losses/policy", "loss_policy"),
        ("losses/value", "loss_value"),
        ("losses/supcon", "loss_supcon"),
        ("policy/entropy_per_step", "entropy_per_step"),
        ("policy/entropy_per_episode", "entropy"),
        ("learner/grad_norm", "grad_norm"),
        ("speed/updates_per_s", "episodes_per_s"),
        ("speed/env_steps_per_s", "env_steps_per_s"),
        ("speed/update_ms", "update_ms"),
        ("learner/policy_lag_mean", "policy_lag_mean"),
        ("learner/policy_lag_max", "policy_lag_max"),
        ("learner/gradient_staleness_mean", "gradient_staleness_mean"),
        ("learner/gradient_staleness_max", "gradient_staleness_max"),
        ("learner/training_success", "training_success"),
        ("learner/supcon_share", "supcon_share"),
        ("learner/episodes", "episodes"),
        ("ngu/intrinsic_reward", "intrinsic_reward"),
        ("losses/inverse_dynamics", "loss_inverse"),
        ("losses/rnd", "loss_rnd"),
    ];
    table.rows()[from..]
        .iter()
        .filter_map(|row| {
            let step = cell(table, row, "updates");
            let values = SCALARS
                .iter()
                .filter_map(|(tag, column)| finite(tag.to_string(), cell(table, row, column)))
                .collect();
            step.is_finite()
                .then(|| (cell(table, row, "unix_time"), step as i64, values))
        })
        .collect()
}

fn storage_events(table: &Table, from: usize) -> Rows {
    const SCALARS: [&str; 7] = [
        "storage_share",
        "sampling_ratio",
        "querying_ratio",
        "richness",
        "success_rate",
        "stored",
        "collected",
    ];
    let (Ok(name), Ok(focused), Ok(target)) = (
        table.column("name"),
        table.column("focused"),
        table.column("target"),
    ) else {
        return Vec::new();
    };
    table.rows()[from..]
        .iter()
        .filter_map(|row| {
            let step = cell(table, row, "learner_updates");
            let target_name = &row[name];
            let mut values: Vec<Value> = SCALARS
                .iter()
                .filter_map(|c| finite(format!("storage/{target_name}/{c}"), cell(table, row, c)))
                .collect();
            // Once per report (the first target's row): the storage's size, and whether
            // adaptive sampling focuses on each target (1) or not (0).
            values.push(Value::Scalar(
                format!("storage/{target_name}/focused"),
                f32::from(u8::from(row[focused] == *target_name)),
            ));
            if row[target] == "0" {
                values.extend(finite(
                    "storage/goal_states".into(),
                    cell(table, row, "goal_states"),
                ));
            }
            step.is_finite()
                .then(|| (cell(table, row, "unix_time"), step as i64, values))
        })
        .collect()
}

fn eval_events(table: &Table, from: usize, wall_time: f64) -> Rows {
    table.rows()[from..]
        .iter()
        .filter_map(|row| {
            let step = cell(table, row, "updates");
            let mut values: Vec<Value> = ["success_rate", "ci_low", "ci_high"]
                .iter()
                .filter_map(|c| finite(format!("eval/{c}"), cell(table, row, c)))
                .collect();
            for column in table.header() {
                let name = if let Some(t) = column.strip_prefix("sr_") {
                    format!("eval/{t}/success_rate")
                } else if let Some(t) = column.strip_prefix("v_") {
                    format!("eval/{t}/goal_state_value")
                } else {
                    continue;
                };
                values.extend(finite(name, cell(table, row, column)));
            }
            step.is_finite().then_some((wall_time, step as i64, values))
        })
        .collect()
}

/// A run's event file, written from its CSV files.
#[derive(Debug)]
pub struct EventLog {
    run_dir: PathBuf,
    path: PathBuf,
    file: File,
    /// Where the reading of learner.csv, storage.csv and eval.csv stands.
    tails: [Tail; 3],
    /// Their rows already written as events.
    written: [usize; 3],
}

impl EventLog {
    /// Starts the run's event file afresh (an earlier writer's files are removed: everything
    /// they held is written again from the CSV files) and writes every row there is so far.
    pub fn open(run_dir: &Path) -> Result<EventLog, ReportError> {
        let dir = run_dir.join(TB_DIR);
        std::fs::create_dir_all(&dir).map_err(io("create", &dir))?;
        for entry in std::fs::read_dir(&dir).map_err(io("read", &dir))?.flatten() {
            if entry.file_name().to_string_lossy().starts_with(PREFIX) {
                std::fs::remove_file(entry.path()).map_err(io("write", &entry.path()))?;
            }
        }
        let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
            .map(|h| h.trim().to_string())
            .unwrap_or_else(|_| "localhost".to_string());
        let time = now();
        let path = dir.join(format!(
            "{PREFIX}{}.{host}.{}",
            time as u64,
            std::process::id()
        ));
        let file = File::create(&path).map_err(io("create", &path))?;
        let mut log = EventLog {
            run_dir: run_dir.to_path_buf(),
            path,
            file,
            tails: Default::default(),
            written: [0; 3],
        };
        let mut first = record(&event(time, 0, &What::FileVersion));
        let manifest = proto::manifest::manifest_path(run_dir);
        if let Ok(text) = std::fs::read_to_string(&manifest) {
            // Indented four spaces: TensorBoard's text plugin shows Markdown, so a code block.
            let block: String = text.lines().map(|l| format!("    {l}\n")).collect();
            let config = What::Summary(vec![Value::Text("config/run.json".into(), block)]);
            first.extend(record(&event(time, 0, &config)));
        }
        log.write(&first)?;
        log.sync()?;
        Ok(log)
    }

    /// The event file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn write(&mut self, bytes: &[u8]) -> Result<(), ReportError> {
        self.file
            .write_all(bytes)
            .and_then(|()| self.file.flush())
            .map_err(io("write", &self.path))
    }

    /// Appends the events of the rows added to the run's CSV files since the last call;
    /// returns how many events were written.
    pub fn sync(&mut self) -> Result<usize, ReportError> {
        let mut bytes = Vec::new();
        let mut events = 0;
        for (k, file) in [LEARNER_CSV, STORAGE_CSV, EVAL_CSV].into_iter().enumerate() {
            let Some(chunk) = self.tails[k].read(&self.run_dir.join(file)) else {
                continue;
            };
            // A file read again from its start (rewritten with new columns) holds the rows
            // already written first.
            let n = chunk.rows.len();
            let from = if chunk.reset {
                self.written[k].min(n)
            } else {
                0
            };
            self.written[k] = if chunk.reset { n } else { self.written[k] + n };
            let table = Table::new(chunk.header, chunk.rows);
            let rows = match k {
                0 => learner_events(&table, from),
                1 => storage_events(&table, from),
                _ => eval_events(&table, from, now()),
            };
            for (wall_time, step, values) in rows {
                bytes.extend(record(&event(wall_time, step, &What::Summary(values))));
                events += 1;
            }
        }
        if !bytes.is_empty() {
            self.write(&bytes)?;
        }
        Ok(events)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A decoder written from the format's definition, independent of the encoder above: it
    /// checks each record's two CRCs and parses `Event` fields by wire type.
    mod decode {
        /// A protobuf field: its number and its value (varint, fixed or bytes).
        #[derive(Debug, Clone, PartialEq)]
        pub enum Field {
            Varint(u64),
            Fixed64([u8; 8]),
            Fixed32([u8; 4]),
            Bytes(Vec<u8>),
        }

        /// CRC-32C (Castagnoli, reflected polynomial 0x82F63B78), bit by bit.
        pub fn crc32c(data: &[u8]) -> u32 {
            let mut crc = !0u32;
            for &b in data {
                crc ^= u32::from(b);
                for _ in 0..8 {
                    crc = if crc & 1 == 1 {
                        (crc >> 1) ^ 0x82F6_3B78
                    } else {
                        crc >> 1
                    };
                }
            }
            !crc
        }

        fn masked(data: &[u8]) -> u32 {
            let c = crc32c(data);
            c.rotate_right(15).wrapping_add(0xa282_ead8)
        }

        /// The records of a TFRecord file, each checked against both its CRCs.
        pub fn records(mut bytes: &[u8]) -> Vec<Vec<u8>> {
            let mut out = Vec::new();
            while !bytes.is_empty() {
                let length: [u8; 8] = bytes[..8].try_into().unwrap();
                let crc = u32::from_le_bytes(bytes[8..12].try_into().unwrap());
                assert_eq!(crc, masked(&length), "length CRC of record {}", out.len());
                let n = u64::from_le_bytes(length) as usize;
                let data = &bytes[12..12 + n];
                let crc = u32::from_le_bytes(bytes[12 + n..16 + n].try_into().unwrap());
                assert_eq!(crc, masked(data), "data CRC of record {}", out.len());
                out.push(data.to_vec());
                bytes = &bytes[16 + n..];
            }
            out
        }

        fn varint(bytes: &[u8], at: &mut usize) -> u64 {
            let (mut v, mut shift) = (0u64, 0);
            loop {
                let b = bytes[*at];
                *at += 1;
                v |= u64::from(b & 0x7f) << shift;
                if b & 0x80 == 0 {
                    return v;
                }
                shift += 7;
            }
        }

        /// The fields of a message, in order.
        pub fn fields(bytes: &[u8]) -> Vec<(u64, Field)> {
            let (mut at, mut out) = (0, Vec::new());
            while at < bytes.len() {
                let key = varint(bytes, &mut at);
                let field = match key & 7 {
                    0 => Field::Varint(varint(bytes, &mut at)),
                    1 => {
                        at += 8;
                        Field::Fixed64(bytes[at - 8..at].try_into().unwrap())
                    }
                    2 => {
                        let n = varint(bytes, &mut at) as usize;
                        at += n;
                        Field::Bytes(bytes[at - n..at].to_vec())
                    }
                    5 => {
                        at += 4;
                        Field::Fixed32(bytes[at - 4..at].try_into().unwrap())
                    }
                    w => panic!("wire type {w}"),
                };
                out.push((key >> 3, field));
            }
            out
        }

        /// The one field `number` of `bytes` as bytes.
        pub fn sub(bytes: &[u8], number: u64) -> Vec<u8> {
            match fields(bytes).into_iter().find(|f| f.0 == number) {
                Some((_, Field::Bytes(b))) => b,
                other => panic!("field {number}: {other:?}"),
            }
        }

        /// An event's (wall time, step, [(tag, simple value)]).
        pub fn scalars(event: &[u8]) -> (f64, u64, Vec<(String, f32)>) {
            let f = fields(event);
            let Some((1, Field::Fixed64(t))) = f.first().cloned() else {
                panic!("no wall_time: {f:?}")
            };
            let Some((2, Field::Varint(step))) = f.get(1).cloned() else {
                panic!("no step: {f:?}")
            };
            let summary = sub(event, 5);
            let values = fields(&summary)
                .into_iter()
                .map(|(n, v)| {
                    assert_eq!(n, 1);
                    let Field::Bytes(v) = v else { panic!() };
                    let tag = String::from_utf8(sub(&v, 1)).unwrap();
                    let Some((_, Field::Fixed32(x))) = fields(&v).into_iter().find(|f| f.0 == 2)
                    else {
                        panic!("{tag} has no simple_value")
                    };
                    (tag, f32::from_le_bytes(x))
                })
                .collect();
            (f64::from_le_bytes(t), step, values)
        }
    }

    /// CRC-32C's check value (of "123456789", 0xE3069283), from the crate and from the
    /// bit-by-bit decoder; the mask of TFRecord worked by hand for CRC 0: rotate right by 15
    /// gives 0, plus 0xa282ead8.
    #[test]
    fn the_crc_is_castagnolis_and_masked_as_tfrecord_says() {
        assert_eq!(crc32c::crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(decode::crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(0u32.rotate_right(15).wrapping_add(0xa282_ead8), 0xa282_ead8);
    }

    /// One scalar event, worked out byte by byte from event.proto: wall_time 1.5 (field 1,
    /// fixed64: key 0x09), step 300 (field 2, varint: key 0x10, 300 = 0xAC 0x02), summary
    /// (field 5, bytes: key 0x2A) of one value (field 1: key 0x0A) with tag "a" (0x0A 0x01
    /// 'a') and simple_value 2.0 (field 2, fixed32: key 0x15, 0x40000000 little-endian).
    #[test]
    fn a_scalar_event_is_the_bytes_event_proto_gives() {
        let got = event(
            1.5,
            300,
            &What::Summary(vec![Value::Scalar("a".into(), 2.0)]),
        );
        let mut expected = vec![0x09];
        expected.extend_from_slice(&1.5f64.to_le_bytes());
        expected.extend_from_slice(&[0x10, 0xAC, 0x02]);
        expected.extend_from_slice(&[0x2A, 10, 0x0A, 8, 0x0A, 1, b'a', 0x15, 0, 0, 0, 0x40]);
        assert_eq!(got, expected);
    }

    /// A made-up run: the file starts with the version event and the config text, then one
    /// event per CSV row with its step and values; rows appended later arrive with `sync`,
    /// once; a new log of the same run replaces the old file rather than adding to it.
    #[test]
    fn a_runs_csv_rows_become_events_once() {
        let dir = std::env::temp_dir().join(format!("lsa-tb-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("run.json"), "{\"map\": \"studio-2n2h\"}\n").unwrap();
        std::fs::write(
            dir.join(LEARNER_CSV),
            "unix_time,updates,loss_total,loss_supcon\n100.5,10,0.5,\n105.5,20,0.25,3.5\n",
        )
        .unwrap();
        std::fs::write(
            dir.join(EVAL_CSV),
            "updates,episodes,success_rate,ci_low,ci_high,sr_Card,v_Card\n20,500,0.25,0.2,0.3,0.5,\n",
        )
        .unwrap();
        let mut log = EventLog::open(&dir).unwrap();
        let records = decode::records(&std::fs::read(log.path()).unwrap());
        assert_eq!(records.len(), 2 + 2 + 1);
        assert_eq!(
            decode::sub(&records[0], 3),
            b"brain.Event:2",
            "the first event names the file version"
        );
        let text = decode::sub(&decode::sub(&decode::sub(&records[1], 5), 1), 8);
        assert!(String::from_utf8_lossy(&text).contains("studio-2n2h"));
        let (t, step, values) = decode::scalars(&records[2]);
        assert_eq!((t, step), (100.5, 10));
        assert_eq!(values, [("losses/total".to_string(), 0.5)]);
        let (_, step, values) = decode::scalars(&records[3]);
        assert_eq!(step, 20);
        assert!(values.contains(&("losses/supcon".to_string(), 3.5)));
        let (_, step, values) = decode::scalars(&records[4]);
        assert_eq!(step, 20);
        assert_eq!(
            values,
            [
                ("eval/success_rate".to_string(), 0.25),
                ("eval/ci_low".to_string(), 0.2),
                ("eval/ci_high".to_string(), 0.3),
                ("eval/Card/success_rate".to_string(), 0.5),
            ]
        );

        std::fs::write(
            dir.join(STORAGE_CSV),
            "unix_time,learner_updates,goal_states,target,name,stored,storage_share,\
             sampling_ratio,querying_ratio,richness,success_rate,focused\n\
             110.0,30,5,0,Card,3,0.6,0.5,0.5,1.5,0.1,Skull\n\
             110.0,30,5,1,Skull,2,0.4,0.5,0.5,1.0,0.0,Skull\n",
        )
        .unwrap();
        assert_eq!(log.sync().unwrap(), 2);
        assert_eq!(log.sync().unwrap(), 0, "nothing new, nothing written");
        let records = decode::records(&std::fs::read(log.path()).unwrap());
        assert_eq!(records.len(), 7);
        let (_, step, card) = decode::scalars(&records[5]);
        assert_eq!(step, 30);
        assert!(card.contains(&("storage/Card/storage_share".to_string(), 0.6)));
        assert!(card.contains(&("storage/Card/focused".to_string(), 0.0)));
        assert!(card.contains(&("storage/goal_states".to_string(), 5.0)));
        let (_, _, skull) = decode::scalars(&records[6]);
        assert!(skull.contains(&("storage/Skull/focused".to_string(), 1.0)));
        assert!(!skull.iter().any(|(tag, _)| tag == "storage/goal_states"));

        drop(log);
        let again = EventLog::open(&dir).unwrap();
        let files: Vec<_> = std::fs::read_dir(dir.join(TB_DIR))
            .unwrap()
            .flatten()
            .collect();
        assert_eq!(files.len(), 1, "the earlier file is replaced");
        assert_eq!(
            decode::records(&std::fs::read(again.path()).unwrap()).len(),
            7
        );
        std::fs::remove_dir_all(dir).unwrap();
    }
}
