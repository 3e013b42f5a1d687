//! TensorBoard's event files, written by the training loop into `RUN/tensorboard/`: a
//! TFRecord stream (each record its length, the masked CRC-32C of the length, the data and
//! the masked CRC-32C of the data) of `tensorflow.Event` messages, the few fields used here
//! declared as prost messages with TensorFlow's field numbers (`event.proto`,
//! `summary.proto`, `tensor.proto`). One file per run with a fixed name, so that a resumed
//! run cuts it back to its length at the checkpoint, as `metrics.csv`, and appends: no step
//! is written twice.

use crate::run::files::cut_back;
use anyhow::{Context, Result};
use prost::Message;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// The subdirectory of a run that holds its event file.
pub const TENSORBOARD_DIR: &str = "tensorboard";

/// The run's event file in [`TENSORBOARD_DIR`] ("tfevents" in its name is what TensorBoard
/// looks for).
pub const EVENTS_FILE: &str = "events.out.tfevents.ddpg-agent";

/// `tensorflow.Event`.
#[derive(Clone, PartialEq, Message)]
struct Event {
    /// Seconds since the Unix epoch.
    #[prost(double, tag = "1")]
    wall_time: f64,
    #[prost(int64, tag = "2")]
    step: i64,
    #[prost(oneof = "What", tags = "3, 5")]
    what: Option<What>,
}

/// `Event.what`.
#[derive(Clone, PartialEq, prost::Oneof)]
enum What {
    /// The first event of a file.
    #[prost(string, tag = "3")]
    FileVersion(String),
    #[prost(message, tag = "5")]
    Summary(Summary),
}

/// `tensorflow.Summary`.
#[derive(Clone, PartialEq, Message)]
struct Summary {
    #[prost(message, repeated, tag = "1")]
    value: Vec<Value>,
}

/// `tensorflow.Summary.Value`.
#[derive(Clone, PartialEq, Message)]
struct Value {
    #[prost(string, tag = "1")]
    tag: String,
    #[prost(message, optional, tag = "9")]
    metadata: Option<SummaryMetadata>,
    #[prost(oneof = "Datum", tags = "2, 8")]
    datum: Option<Datum>,
}

/// `Summary.Value.value`.
#[derive(Clone, PartialEq, prost::Oneof)]
enum Datum {
    #[prost(float, tag = "2")]
    SimpleValue(f32),
    #[prost(message, tag = "8")]
    Tensor(TensorProto),
}

/// `tensorflow.SummaryMetadata`: which plugin draws a value.
#[derive(Clone, PartialEq, Message)]
struct SummaryMetadata {
    #[prost(message, optional, tag = "1")]
    plugin_data: Option<PluginData>,
}

/// `SummaryMetadata.PluginData`.
#[derive(Clone, PartialEq, Message)]
struct PluginData {
    #[prost(string, tag = "1")]
    plugin_name: String,
}

/// `tensorflow.TensorProto`, for a scalar string (no shape: rank 0).
#[derive(Clone, PartialEq, Message)]
struct TensorProto {
    #[prost(int32, tag = "1")]
    dtype: i32,
    #[prost(message, optional, tag = "2")]
    tensor_shape: Option<TensorShapeProto>,
    #[prost(bytes = "vec", repeated, tag = "8")]
    string_val: Vec<Vec<u8>>,
}

/// `tensorflow.TensorShapeProto` with no dimensions.
#[derive(Clone, PartialEq, Message)]
struct TensorShapeProto {}

/// `tensorflow.DataType.DT_STRING`.
const DT_STRING: i32 = 7;

/// CRC-32C (Castagnoli), as TFRecord frames its records.
const CRC32C: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISCSI);

/// TFRecord's masked CRC: rotated right by 15 bits, plus a constant.
fn masked_crc(data: &[u8]) -> u32 {
    let crc = CRC32C.checksum(data);
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// One TFRecord: length, masked CRC of the length, data, masked CRC of the data.
fn record(data: &[u8]) -> Vec<u8> {
    let len = (data.len() as u64).to_le_bytes();
    let mut out = Vec::with_capacity(data.len() + 16);
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc(&len).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc(data).to_le_bytes());
    out
}

fn now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// A run's event file as the training loop appends to it.
pub struct EventWriter {
    path: PathBuf,
    file: BufWriter<File>,
    /// Time spent encoding and writing events, s.
    busy_s: f64,
}

impl EventWriter {
    /// A new event file for run directory `run` (the run's earlier one replaced), starting
    /// with its file-version event.
    pub fn create(run: &Path) -> Result<Self> {
        let dir = run.join(TENSORBOARD_DIR);
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create {}", dir.display()))?;
        let path = dir.join(EVENTS_FILE);
        let file =
            File::create(&path).with_context(|| format!("cannot create {}", path.display()))?;
        let mut writer = Self {
            path,
            file: BufWriter::new(file),
            busy_s: 0.0,
        };
        writer.write(Event {
            wall_time: now_s(),
            step: 0,
            what: Some(What::FileVersion("brain.Event:2".into())),
        })?;
        Ok(writer)
    }

    /// The event file of run directory `run` cut back to `bytes` (its length at a resume
    /// checkpoint) and continued; a new one when the checkpoint recorded none (0).
    pub fn resume(run: &Path, bytes: u64) -> Result<Self> {
        if bytes == 0 {
            return Self::create(run);
        }
        let path = run.join(TENSORBOARD_DIR).join(EVENTS_FILE);
        let file = cut_back(&path, bytes)?;
        Ok(Self {
            path,
            file: BufWriter::new(file),
            busy_s: 0.0,
        })
    }

    /// Scalars at `step`, in one event.
    pub fn scalars(&mut self, step: usize, values: &[(&str, f64)]) -> Result<()> {
        let value = values
            .iter()
            .map(|&(tag, v)| Value {
                tag: tag.to_string(),
                metadata: None,
                datum: Some(Datum::SimpleValue(v as f32)),
            })
            .collect();
        self.summary(step, value)
    }

    /// A text (Markdown) at `step`, for TensorBoard's text tab.
    pub fn text(&mut self, step: usize, tag: &str, markdown: &str) -> Result<()> {
        let value = Value {
            tag: tag.to_string(),
            metadata: Some(SummaryMetadata {
                plugin_data: Some(PluginData {
                    plugin_name: "text".into(),
                }),
            }),
            datum: Some(Datum::Tensor(TensorProto {
                dtype: DT_STRING,
                tensor_shape: Some(TensorShapeProto {}),
                string_val: vec![markdown.as_bytes().to_vec()],
            })),
        };
        self.summary(step, vec![value])
    }

    fn summary(&mut self, step: usize, value: Vec<Value>) -> Result<()> {
        self.write(Event {
            wall_time: now_s(),
            step: step as i64,
            what: Some(What::Summary(Summary { value })),
        })
    }

    fn write(&mut self, event: Event) -> Result<()> {
        let t0 = std::time::Instant::now();
        self.file
            .write_all(&record(&event.encode_to_vec()))
            .with_context(|| format!("cannot write {}", self.path.display()))?;
        self.busy_s += t0.elapsed().as_secs_f64();
        Ok(())
    }

    /// Writes out the buffered events.
    pub fn flush(&mut self) -> Result<()> {
        let t0 = std::time::Instant::now();
        self.file
            .flush()
            .with_context(|| format!("cannot write {}", self.path.display()))?;
        self.busy_s += t0.elapsed().as_secs_f64();
        Ok(())
    }

    /// Time spent encoding and writing events so far, s.
    pub fn busy_s(&self) -> f64 {
        self.busy_s
    }

    /// The file's length, bytes, its buffered events written out first.
    pub fn len(&mut self) -> Result<u64> {
        self.flush()?;
        Ok(self.file.get_ref().metadata()?.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_are_framed_with_tfrecords_masked_crc32c() {
        // CRC-32C of "123456789" is 0xe3069283 (RFC 3720's check value).
        assert_eq!(CRC32C.checksum(b"123456789"), 0xe306_9283);
        let framed = record(b"abc");
        assert_eq!(framed.len(), 8 + 4 + 3 + 4);
        assert_eq!(&framed[..8], &3u64.to_le_bytes());
        // TensorFlow's mask, spelled out: ((crc >> 15) | (crc << 17)) + 0xa282ead8, mod 2^32.
        let crc = u64::from(CRC32C.checksum(&framed[..8]));
        let masked = ((((crc >> 15) | (crc << 17)) & 0xffff_ffff) + 0xa282_ead8) as u32;
        assert_eq!(&framed[8..12], &masked.to_le_bytes());
        assert_eq!(&framed[12..15], b"abc");
    }

    #[test]
    fn a_resumed_file_is_cut_back_to_the_checkpoint_and_goes_on() {
        let run = std::env::temp_dir().join(format!("tb-resume-{}", std::process::id()));
        let mut w = EventWriter::create(&run).unwrap();
        w.scalars(1, &[("a", 1.0)]).unwrap();
        let at_checkpoint = w.len().unwrap();
        w.scalars(2, &[("a", 2.0)]).unwrap();
        w.flush().unwrap();
        drop(w);
        let mut w = EventWriter::resume(&run, at_checkpoint).unwrap();
        assert_eq!(w.len().unwrap(), at_checkpoint);
        w.scalars(2, &[("a", 2.0)]).unwrap();
        w.text(2, "policy", "| a | b |").unwrap();
        assert!(w.len().unwrap() > at_checkpoint);
        std::fs::remove_dir_all(&run).unwrap();
    }
}
