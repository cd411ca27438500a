//! MCAP files in and out: the writer both file kinds share, and a reader that checks a file's
//! record structure before the mcap crate sees it, so that no length field in a damaged or
//! crafted file can make it allocate without bound or read past the end.

use super::error::FormatError;
use crate::geometry::Point3;
use foxglove::messages::{Pose, Quaternion, Timestamp, Vector3};
use foxglove::Encode;
use mcap::records::MessageHeader;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// The largest decompressed chunk a reader accepts. A capture's chunk is one lattice node
/// (about 0.8 MB at 256 px faces, 13 MB at 1024 px); anything near this is damage.
pub const MAX_CHUNK_BYTES: u64 = 256 << 20;

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> FormatError + '_ {
    move |source| FormatError::Io { path: path.to_path_buf(), source }
}

fn mcap_err(path: &Path) -> impl FnOnce(mcap::McapError) -> FormatError + '_ {
    move |source| FormatError::Mcap { path: path.to_path_buf(), source }
}

/// JSON schema text for a record type, as MCAP's `jsonschema` encoding wants it.
pub(crate) fn json_schema_of<T: JsonSchema>() -> Vec<u8> {
    serde_json::to_vec(&schemars::schema_for!(T)).unwrap_or_default()
}

pub(crate) fn timestamp(ns: u64) -> Timestamp {
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

pub(crate) fn foxglove_pose(p: Point3, q: [f64; 4]) -> Pose {
    Pose {
        position: Some(Vector3 { x: p[0], y: p[1], z: p[2] }),
        orientation: Some(Quaternion { x: q[0], y: q[1], z: q[2], w: q[3] }),
    }
}

/// Writes MCAP files with foxglove protobuf and JSON channels.
pub(crate) struct McapOut {
    pub path: PathBuf,
    tmp: PathBuf,
    pub writer: mcap::Writer<BufWriter<File>>,
    channels: HashMap<String, u16>,
    sequence: u32,
}

impl McapOut {
    /// Starts writing to a temporary file beside `path`; `finish` renames it into place, so an
    /// interrupted writer never leaves a half file under the real name.
    pub fn create(path: &Path, profile: &str, one_chunk_per_flush: bool) -> Result<Self, FormatError> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(io_err(path))?;
        }
        let tmp = path.with_extension("mcap.partial");
        let file = File::create(&tmp).map_err(io_err(path))?;
        let mut opts = mcap::WriteOptions::new().profile(profile).library("vln").compression(Some(mcap::Compression::Zstd));
        if one_chunk_per_flush {
            opts = opts.chunk_size(None);
        }
        let writer = opts.create(BufWriter::new(file)).map_err(mcap_err(path))?;
        Ok(Self { path: path.to_path_buf(), tmp, writer, channels: HashMap::new(), sequence: 0 })
    }

    fn channel(&mut self, topic: &str, schema_name: &str, schema_encoding: &str, schema: &[u8], encoding: &str) -> Result<u16, FormatError> {
        if let Some(&id) = self.channels.get(topic) {
            return Ok(id);
        }
        let sid = self.writer.add_schema(schema_name, schema_encoding, schema).map_err(mcap_err(&self.path))?;
        let id = self.writer.add_channel(sid, topic, encoding, &BTreeMap::new()).map_err(mcap_err(&self.path))?;
        self.channels.insert(topic.to_string(), id);
        Ok(id)
    }

    fn write_raw(&mut self, channel_id: u16, log_time: u64, data: &[u8]) -> Result<(), FormatError> {
        self.sequence += 1;
        let header = MessageHeader { channel_id, sequence: self.sequence, log_time, publish_time: log_time };
        self.writer.write_to_known_channel(&header, data).map_err(mcap_err(&self.path))
    }

    pub fn write_proto<M: Encode>(&mut self, topic: &str, log_time: u64, msg: &M) -> Result<(), FormatError> {
        let schema = M::get_schema().ok_or_else(|| FormatError::bad(&self.path, topic, "message type has no schema"))?;
        let id = self.channel(topic, &schema.name, &schema.encoding, &schema.data, &M::get_message_encoding())?;
        let mut buf = Vec::with_capacity(msg.encoded_len().unwrap_or(1024));
        msg.encode(&mut buf).map_err(|e| FormatError::bad(&self.path, topic, e))?;
        self.write_raw(id, log_time, &buf)
    }

    pub fn write_json<T: Serialize + JsonSchema>(&mut self, topic: &str, schema_name: &str, log_time: u64, value: &T) -> Result<(), FormatError> {
        let id = self.channel(topic, schema_name, "jsonschema", &json_schema_of::<T>(), "json")?;
        let data = serde_json::to_vec(value).map_err(|e| FormatError::bad(&self.path, topic, e))?;
        self.write_raw(id, log_time, &data)
    }

    /// [`McapOut::write_json`] with the schema given (a type's schema trimmed to what a file
    /// holds).
    pub fn write_json_with_schema<T: Serialize>(&mut self, topic: &str, schema_name: &str, schema: &[u8], log_time: u64, value: &T) -> Result<(), FormatError> {
        let id = self.channel(topic, schema_name, "jsonschema", schema, "json")?;
        let data = serde_json::to_vec(value).map_err(|e| FormatError::bad(&self.path, topic, e))?;
        self.write_raw(id, log_time, &data)
    }

    /// Ends the current chunk, so the next message starts a new one.
    pub fn end_chunk(&mut self) -> Result<(), FormatError> {
        self.writer.flush().map_err(mcap_err(&self.path))
    }

    /// Gives up: the temporary file is removed, nothing is left under the real name.
    pub fn abandon(self) {
        let tmp = self.tmp.clone();
        drop(self);
        let _ = std::fs::remove_file(tmp);
    }

    pub fn finish(mut self) -> Result<(), FormatError> {
        self.writer.finish().map_err(mcap_err(&self.path))?;
        drop(self.writer);
        std::fs::rename(&self.tmp, &self.path).map_err(io_err(&self.path))
    }
}


/// An MCAP file read whole into memory with its summary: the shared reading machinery.
///
/// Captures are read, not memory-mapped: a file truncated or rewritten by another program
/// while mapped would kill the process with SIGBUS; a copy in memory cannot change.
pub(crate) struct McapIn {
    pub path: PathBuf,
    pub bytes: Vec<u8>,
    pub summary: mcap::read::Summary,
    /// SHA-256 of the file, hex (a run records what it read).
    pub sha256: String,
}

impl McapIn {
    pub fn open(path: &Path) -> Result<Self, FormatError> {
        use sha2::Digest;
        let bytes = std::fs::read(path).map_err(io_err(path))?;
        let chunks = walk_records(path, &bytes)?;
        let summary = mcap::read::Summary::read(&bytes).map_err(mcap_err(path))?.ok_or_else(|| FormatError::NoSummary { path: path.to_path_buf() })?;
        check_chunk_indexes(path, &chunks, &summary)?;
        let sha256 = crate::results::hex(&sha2::Sha256::digest(&bytes));
        Ok(Self { path: path.to_path_buf(), bytes, summary, sha256 })
    }

    pub fn topic_id(&self, topic: &str) -> Option<u16> {
        self.summary.channels.values().find(|c| c.topic == topic).map(|c| c.id)
    }

    pub fn require_topic(&self, topic: &str) -> Result<u16, FormatError> {
        self.topic_id(topic).ok_or_else(|| FormatError::MissingChannel { path: self.path.clone(), topic: topic.into() })
    }

    /// The messages of one chunk, in file order. The chunk is decompressed here into a buffer
    /// of exactly its declared size (bounded when the file was opened) and then read as an
    /// uncompressed chunk: a record length inside damaged data can then claim no more than the
    /// chunk holds, where the mcap crate's own chunk reader would reserve whatever it claims.
    pub fn chunk_messages(&self, idx: &mcap::records::ChunkIndex) -> Result<Vec<mcap::Message<'static>>, FormatError> {
        let path = &self.path;
        let record = format!("chunk at byte {}", idx.chunk_start_offset);
        // The index was matched to a chunk record of the file when it was opened.
        let start = idx.chunk_start_offset as usize;
        let body = &self.bytes[start + 9..start + idx.chunk_length as usize];
        let (mut header, data) = match mcap::read::parse_record(OP_CHUNK, body).map_err(mcap_err(path))? {
            mcap::records::Record::Chunk { header, data } => (header, data),
            _ => return Err(FormatError::bad(path, record, "not a chunk")),
        };
        let size = header.uncompressed_size as usize;
        let plain: Vec<u8> = match header.compression.as_str() {
            "" => data.into_owned(),
            "zstd" => zstd::bulk::decompress(&data, size).map_err(|e| FormatError::bad(path, &record, format!("zstd: {e}")))?,
            other => return Err(FormatError::bad(path, record, format!("compression `{other}` is not supported (vln writes zstd)"))),
        };
        if plain.len() != size {
            return Err(FormatError::bad(path, record, format!("decompresses to {} bytes, its header says {size}", plain.len())));
        }
        header.compression = String::new();
        header.compressed_size = size as u64;
        let mut out = Vec::new();
        for r in mcap::read::ChunkReader::new(header, &plain).map_err(mcap_err(path))? {
            if let mcap::records::Record::Message { header, data } = r.map_err(mcap_err(path))? {
                let channel = self.summary.channels.get(&header.channel_id).cloned().ok_or_else(|| FormatError::bad(path, &record, format!("message on unknown channel {}", header.channel_id)))?;
                out.push(mcap::Message { channel, sequence: header.sequence, log_time: header.log_time, publish_time: header.publish_time, data: std::borrow::Cow::Owned(data.into_owned()) });
            }
        }
        Ok(out)
    }

    /// Every message of the file in order (chunk by chunk, as the summary indexes them).
    pub fn all_messages(&self) -> Result<Vec<mcap::Message<'static>>, FormatError> {
        let mut indexes: Vec<&mcap::records::ChunkIndex> = self.summary.chunk_indexes.iter().collect();
        indexes.sort_by_key(|c| c.chunk_start_offset);
        let mut out = Vec::new();
        for idx in indexes {
            out.extend(self.chunk_messages(idx)?);
        }
        Ok(out)
    }

    /// Messages of the chunks whose time range contains `t`, as (topic, data) pairs.
    pub fn messages_at(&self, t: u64) -> Result<Vec<(String, Vec<u8>)>, FormatError> {
        let mut out = Vec::new();
        for idx in self.summary.chunk_indexes.iter().filter(|c| c.message_start_time <= t && t <= c.message_end_time) {
            for m in self.chunk_messages(idx)? {
                if m.log_time == t {
                    out.push((m.channel.topic.clone(), m.data.into_owned()));
                }
            }
        }
        Ok(out)
    }

    /// Every message of one topic at time `t`, in file order.
    pub fn topic_at(&self, topic: &str, t: u64) -> Result<Vec<Vec<u8>>, FormatError> {
        self.require_topic(topic)?;
        Ok(self.messages_at(t)?.into_iter().filter(|(tp, _)| tp == topic).map(|(_, d)| d).collect())
    }

    pub fn json_at<T: for<'de> Deserialize<'de>>(&self, topic: &str, t: u64) -> Result<T, FormatError> {
        let msgs = self.topic_at(topic, t)?;
        let data = msgs.first().ok_or_else(|| FormatError::bad(&self.path, topic, "no message"))?;
        serde_json::from_slice(data).map_err(|e| FormatError::bad(&self.path, topic, e))
    }
}


const OP_CHUNK: u8 = 0x06;

fn le_u64(b: &[u8], at: usize) -> Option<u64> {
    b.get(at..at.checked_add(8)?).map(|s| u64::from_le_bytes(s.try_into().unwrap_or([0; 8])))
}

fn le_u32(b: &[u8], at: usize) -> Option<u32> {
    b.get(at..at.checked_add(4)?).map(|s| u32::from_le_bytes(s.try_into().unwrap_or([0; 4])))
}

/// A chunk record found by the structure check: where it starts, its whole length (opcode and
/// length field included) and the uncompressed size its header declares.
struct ChunkAt {
    start: u64,
    length: u64,
    uncompressed: u64,
}

/// Walk every top-level record: magic at both ends, each record's length within the file, and
/// each chunk's header fields within its record and its declared size bounded.
fn walk_records(path: &Path, b: &[u8]) -> Result<Vec<ChunkAt>, FormatError> {
    let bad = |at: usize, reason: String| FormatError::bad(path, format!("byte {at}"), reason);
    let magic = mcap::MAGIC;
    if b.len() < 2 * magic.len() + 9 || !b.starts_with(magic) {
        return Err(FormatError::bad(path, "file header", "not an MCAP file (the leading magic bytes are missing)"));
    }
    if !b.ends_with(magic) {
        return Err(FormatError::bad(path, "file end", "the trailing magic bytes are missing: the file is truncated or was not finished"));
    }
    let end = b.len() - magic.len();
    let mut at = magic.len();
    let mut chunks = Vec::new();
    while at < end {
        let op = b[at];
        let len = le_u64(b, at + 1).ok_or_else(|| bad(at, "record header runs past the end of the file".into()))?;
        let body = at + 9;
        if len > (end - body.min(end)) as u64 {
            return Err(bad(at, format!("record (opcode 0x{op:02x}) claims {len} bytes, only {} remain", end.saturating_sub(body))));
        }
        let body_end = body + len as usize;
        if op == OP_CHUNK {
            // start time, end time, uncompressed size, crc, compression string, records length
            let uncompressed = le_u64(b, body + 16).filter(|_| body + 28 <= body_end).ok_or_else(|| bad(at, "chunk header is cut short".into()))?;
            let clen = le_u32(b, body + 28).ok_or_else(|| bad(at, "chunk header is cut short".into()))? as usize;
            let rec_len_at = (body + 32).checked_add(clen).filter(|&x| x + 8 <= body_end).ok_or_else(|| bad(at, "chunk compression name runs past its record".into()))?;
            let records = le_u64(b, rec_len_at).unwrap_or(u64::MAX);
            if records > (body_end - rec_len_at - 8) as u64 {
                return Err(bad(at, format!("chunk claims {records} bytes of records, its record holds {}", body_end - rec_len_at - 8)));
            }
            if uncompressed > MAX_CHUNK_BYTES {
                return Err(bad(at, format!("chunk claims {uncompressed} uncompressed bytes (at most {MAX_CHUNK_BYTES} are accepted)")));
            }
            if clen == 0 && uncompressed != records {
                return Err(bad(at, format!("uncompressed chunk claims {uncompressed} bytes but holds {records}")));
            }
            chunks.push(ChunkAt { start: at as u64, length: 9 + len, uncompressed });
        }
        at = body_end;
    }
    Ok(chunks)
}

/// Every chunk index must point at a chunk record the walk found, with its length and size:
/// the mcap crate trusts these offsets when it reads a chunk.
fn check_chunk_indexes(path: &Path, chunks: &[ChunkAt], summary: &mcap::read::Summary) -> Result<(), FormatError> {
    let by_start: HashMap<u64, &ChunkAt> = chunks.iter().map(|c| (c.start, c)).collect();
    for (i, idx) in summary.chunk_indexes.iter().enumerate() {
        let ok = by_start.get(&idx.chunk_start_offset).is_some_and(|c| c.length == idx.chunk_length && c.uncompressed == idx.uncompressed_size);
        if !ok {
            return Err(FormatError::bad(path, format!("chunk index {i}"), format!("points at offset {} (length {}), where no such chunk is; the summary does not match the data", idx.chunk_start_offset, idx.chunk_length)));
        }
    }
    Ok(())
}
