//! TensorBoard event files: every metrics row as scalars, so `tensorboard --logdir runs` shows a
//! run's curves while it trains.
//!
//! The format is TensorFlow's: a file `events.out.tfevents.<unix seconds>.<host>.<pid>.<n>` of
//! records, each `u64 length (LE) · masked CRC-32C of the length · an Event protobuf · masked
//! CRC-32C of it`. The first event holds `file_version = "brain.Event:2"`; every other holds a
//! `Summary` of `simple_value` scalars at `step` = the row's env steps. Only the three messages
//! needed are declared here, with TensorFlow's field numbers.

use pegmarl_core::process::unix_seconds;
use prost::Message;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// `tensorflow.Event`, with the two payloads this writer uses.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Event {
    /// Seconds since the Unix epoch.
    #[prost(double, tag = "1")]
    pub wall_time: f64,
    /// The x axis of the scalars (env steps).
    #[prost(int64, tag = "2")]
    pub step: i64,
    /// What the event carries.
    #[prost(oneof = "EventPayload", tags = "3, 5")]
    pub payload: Option<EventPayload>,
}

/// `tensorflow.Event.what`.
#[derive(Clone, PartialEq, prost::Oneof)]
pub enum EventPayload {
    /// The first event of a file.
    #[prost(string, tag = "3")]
    FileVersion(String),
    /// Scalars.
    #[prost(message, tag = "5")]
    Summary(Summary),
}

/// `tensorflow.Summary`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Summary {
    /// One entry per scalar.
    #[prost(message, repeated, tag = "1")]
    pub value: Vec<SummaryValue>,
}

/// `tensorflow.Summary.Value` with its `simple_value` (field 2 of its `value` one-of). A one-of
/// member is written whenever it is set, 0.0 included; as a plain proto3 `float` prost would
/// leave a 0.0 out, and TensorBoard drops a value with no member set (every all-zero curve —
/// success rate before the first success — was missing from its scalars).
#[derive(Clone, PartialEq, prost::Message)]
pub struct SummaryValue {
    /// The curve's name.
    #[prost(string, tag = "1")]
    pub tag: String,
    /// The value.
    #[prost(float, optional, tag = "2")]
    pub simple_value: Option<f32>,
    /// An image (field 4 of the same one-of).
    #[prost(message, optional, tag = "4")]
    pub image: Option<Image>,
}

/// `tensorflow.Summary.Image`: an encoded PNG and its size.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Image {
    /// Pixels.
    #[prost(int32, tag = "1")]
    pub height: i32,
    /// Pixels.
    #[prost(int32, tag = "2")]
    pub width: i32,
    /// 3 = RGB, 4 = RGBA.
    #[prost(int32, tag = "3")]
    pub colorspace: i32,
    /// The PNG file's bytes.
    #[prost(bytes = "vec", tag = "4")]
    pub encoded_image_string: Vec<u8>,
}

/// The `file_version` TensorBoard expects.
pub const FILE_VERSION: &str = "brain.Event:2";

/// Why an event file could not be written or read back.
#[derive(Debug, thiserror::Error)]
pub enum EventFileError {
    /// The file could not be created, written or read.
    #[error("TensorBoard event file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A record is cut short, fails its checksum or does not decode.
    #[error("TensorBoard event file {path}: record at byte {offset}: {reason}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// Where the record starts.
        offset: usize,
        /// What is wrong.
        reason: String,
    },
}

/// Appends events to one new event file.
#[derive(Debug)]
pub struct EventWriter {
    path: PathBuf,
    file: BufWriter<File>,
}

impl EventWriter {
    /// Creates `dir` (if needed) and a new event file in it, with its file-version event.
    pub fn create(dir: &Path) -> Result<Self, EventFileError> {
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| EventFileError::Io { path, source }
        };
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let now = unix_seconds();
        // Part of a file name: a host name with other characters is left out.
        let host = Some(pegmarl_core::process::host_name())
            .filter(|h| h.chars().all(|c| c.is_ascii_alphanumeric() || c == '-'))
            .unwrap_or_else(|| "localhost".to_owned());
        // Unique per process and writer: a resumed run adds a file, never overwrites one.
        static WRITERS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let n = WRITERS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let name = format!(
            "events.out.tfevents.{}.{host}.{}.{n}",
            now as u64,
            std::process::id()
        );
        let path = dir.join(name);
        let file = File::create_new(&path).map_err(io(&path))?;
        let mut writer = EventWriter {
            path,
            file: BufWriter::new(file),
        };
        writer.write(&Event {
            wall_time: now,
            step: 0,
            payload: Some(EventPayload::FileVersion(FILE_VERSION.to_owned())),
        })?;
        Ok(writer)
    }

    /// The file written to.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// One event of the finite `scalars` at `step`, flushed (non-finite values — metrics not
    /// produced this iteration — are left out).
    pub fn scalars(&mut self, step: i64, scalars: &[(&str, f64)]) -> Result<(), EventFileError> {
        let value = scalars
            .iter()
            .filter(|(_, v)| v.is_finite())
            .map(|&(tag, v)| SummaryValue {
                tag: tag.to_owned(),
                simple_value: Some(v as f32),
                image: None,
            })
            .collect();
        self.write(&Event {
            wall_time: unix_seconds(),
            step,
            payload: Some(EventPayload::Summary(Summary { value })),
        })
    }

    /// One event of a PNG image under `tag` at `step` (`png`: the file's bytes; its size and
    /// colour type are read from its header, which must be a PNG's).
    pub fn png(&mut self, step: i64, tag: &str, png: Vec<u8>) -> Result<(), EventFileError> {
        let (width, height, colorspace) =
            png_header(&png).ok_or_else(|| EventFileError::Corrupt {
                path: self.path.clone(),
                offset: 0,
                reason: format!("image {tag}: not an RGB or RGBA PNG"),
            })?;
        let value = vec![SummaryValue {
            tag: tag.to_owned(),
            simple_value: None,
            image: Some(Image {
                height,
                width,
                colorspace,
                encoded_image_string: png,
            }),
        }];
        self.write(&Event {
            wall_time: unix_seconds(),
            step,
            payload: Some(EventPayload::Summary(Summary { value })),
        })
    }

    fn write(&mut self, event: &Event) -> Result<(), EventFileError> {
        let data = event.encode_to_vec();
        let len = (data.len() as u64).to_le_bytes();
        let mut record = Vec::with_capacity(data.len() + 16);
        record.extend_from_slice(&len);
        record.extend_from_slice(&masked_crc32c(&len).to_le_bytes());
        record.extend_from_slice(&data);
        record.extend_from_slice(&masked_crc32c(&data).to_le_bytes());
        self.file
            .write_all(&record)
            .and_then(|()| self.file.flush())
            .map_err(|source| EventFileError::Io {
                path: self.path.clone(),
                source,
            })
    }
}

/// Width, height and TensorBoard colour space (3 RGB, 4 RGBA) from a PNG's IHDR chunk.
fn png_header(png: &[u8]) -> Option<(i32, i32, i32)> {
    const SIGNATURE: &[u8] = b"\x89PNG\r\n\x1a\n";
    if png.len() < 26 || &png[..8] != SIGNATURE || &png[12..16] != b"IHDR" {
        return None;
    }
    let be = |at: usize| i32::from_be_bytes(png[at..at + 4].try_into().expect("4 bytes"));
    let colorspace = match png[25] {
        2 => 3,
        6 => 4,
        _ => return None,
    };
    Some((be(16), be(20), colorspace))
}

/// Every event of the file at `path`, every record's checksums verified.
pub fn read_events(path: &Path) -> Result<Vec<Event>, EventFileError> {
    let bytes = std::fs::read(path).map_err(|source| EventFileError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut events = Vec::new();
    let mut at = 0;
    while at < bytes.len() {
        let corrupt = |reason: &str| EventFileError::Corrupt {
            path: path.to_path_buf(),
            offset: at,
            reason: reason.to_owned(),
        };
        let header = bytes.get(at..at + 12).ok_or_else(|| corrupt("cut short"))?;
        let (len_bytes, len_crc) = header.split_at(8);
        if masked_crc32c(len_bytes).to_le_bytes() != len_crc {
            return Err(corrupt("length checksum mismatch"));
        }
        let len = u64::from_le_bytes(len_bytes.try_into().expect("8 bytes"));
        let len = usize::try_from(len).map_err(|_| corrupt("length too large"))?;
        let start = at + 12;
        let end = start
            .checked_add(len)
            .filter(|&e| e + 4 <= bytes.len())
            .ok_or_else(|| corrupt("cut short"))?;
        let data = &bytes[start..end];
        if masked_crc32c(data).to_le_bytes() != bytes[end..end + 4] {
            return Err(corrupt("data checksum mismatch"));
        }
        events.push(Event::decode(data).map_err(|e| corrupt(&e.to_string()))?);
        at = end + 4;
    }
    Ok(events)
}

/// CRC-32C (Castagnoli, reflected polynomial 0x82F63B78), as TFRecord uses it.
pub fn crc32c(data: &[u8]) -> u32 {
    const TABLE: [u32; 256] = {
        let mut table = [0u32; 256];
        let mut i = 0;
        while i < 256 {
            let mut c = i as u32;
            let mut k = 0;
            while k < 8 {
                c = if c & 1 != 0 {
                    0x82F6_3B78 ^ (c >> 1)
                } else {
                    c >> 1
                };
                k += 1;
            }
            table[i] = c;
            i += 1;
        }
        table
    };
    let mut crc = !0u32;
    for &b in data {
        crc = TABLE[((crc ^ u32::from(b)) & 0xff) as usize] ^ (crc >> 8);
    }
    !crc
}

/// TFRecord's masked CRC: rotated right by 15 bits plus a constant.
pub fn masked_crc32c(data: &[u8]) -> u32 {
    crc32c(data).rotate_right(15).wrapping_add(0xa282_ead8)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The check values of the CRC-32C standard (RFC 3720, B.4) and its usual test string.
    #[test]
    fn crc32c_golden_values() {
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(crc32c(&[0u8; 32]), 0x8A91_36AA);
        assert_eq!(crc32c(&[0xffu8; 32]), 0x62A8_AB43);
        assert_eq!(crc32c(b""), 0);
    }

    #[test]
    fn scalars_read_back_with_their_steps_and_the_file_version_first() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = EventWriter::create(&dir.path().join("tb")).unwrap();
        w.scalars(
            4096,
            &[
                ("mean_return", 1.5),
                ("entropy", f64::NAN),
                ("success", 0.0),
            ],
        )
        .unwrap();
        w.scalars(8192, &[("mean_return", 2.25)]).unwrap();
        let name = w.path().file_name().unwrap().to_str().unwrap().to_owned();
        assert!(name.starts_with("events.out.tfevents."), "{name}");
        let events = read_events(w.path()).unwrap();
        assert_eq!(events.len(), 3);
        assert_eq!(
            events[0].payload,
            Some(EventPayload::FileVersion(FILE_VERSION.to_owned()))
        );
        let scalar = |e: &Event| match &e.payload {
            Some(EventPayload::Summary(s)) => s
                .value
                .iter()
                .map(|v| (v.tag.clone(), v.simple_value))
                .collect::<Vec<_>>(),
            other => panic!("not a summary: {other:?}"),
        };
        assert_eq!(events[1].step, 4096);
        // A 0.0 is written like any other value (TensorBoard drops a value with none).
        assert_eq!(
            scalar(&events[1]),
            vec![
                ("mean_return".to_owned(), Some(1.5)),
                ("success".to_owned(), Some(0.0))
            ]
        );
        assert_eq!(events[2].step, 8192);
        assert_eq!(
            scalar(&events[2]),
            vec![("mean_return".to_owned(), Some(2.25))]
        );
    }

    /// The first bytes of a PNG: signature and IHDR (width, height, bit depth, colour type).
    fn png_start(width: u32, height: u32, colour_type: u8) -> Vec<u8> {
        let mut png = b"\x89PNG\r\n\x1a\n\0\0\0\x0dIHDR".to_vec();
        png.extend_from_slice(&width.to_be_bytes());
        png.extend_from_slice(&height.to_be_bytes());
        png.extend_from_slice(&[8, colour_type, 0, 0, 0]);
        png
    }

    #[test]
    fn an_image_carries_the_pngs_bytes_and_size_and_a_non_png_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = EventWriter::create(dir.path()).unwrap();
        let png = png_start(800, 480, 6);
        w.png(20480, "curves/mean_return", png.clone()).unwrap();
        let events = read_events(w.path()).unwrap();
        let Some(EventPayload::Summary(s)) = &events[1].payload else {
            panic!("{:?}", events[1]);
        };
        assert_eq!(events[1].step, 20480);
        let image = s.value[0].image.as_ref().unwrap();
        assert_eq!((image.width, image.height, image.colorspace), (800, 480, 4));
        assert_eq!(image.encoded_image_string, png);
        assert_eq!(s.value[0].simple_value, None);
        assert_eq!(png_header(&png_start(3, 2, 2)), Some((3, 2, 3)));
        for bad in [b"GIF89a...................".to_vec(), png_start(3, 2, 0)] {
            let err = w.png(1, "x", bad).unwrap_err().to_string();
            assert!(err.contains("not an RGB or RGBA PNG"), "{err}");
        }
    }

    #[test]
    fn a_damaged_record_is_reported_with_its_offset() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = EventWriter::create(dir.path()).unwrap();
        w.scalars(1, &[("x", 1.0)]).unwrap();
        let path = w.path().to_path_buf();
        drop(w);
        let mut bytes = std::fs::read(&path).unwrap();
        let last = bytes.len() - 6;
        bytes[last] ^= 0x40;
        std::fs::write(&path, &bytes).unwrap();
        let err = read_events(&path).unwrap_err().to_string();
        assert!(err.contains("data checksum mismatch"), "{err}");
        bytes.truncate(bytes.len() - 3);
        std::fs::write(&path, &bytes).unwrap();
        assert!(
            read_events(&path)
                .unwrap_err()
                .to_string()
                .contains("cut short")
        );
    }
}
