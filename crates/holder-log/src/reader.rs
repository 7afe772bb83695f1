//! The log reader: opens a file, recovers what a damaged or cut-off file still holds, and gives
//! the messages back in log-time order, decoded into the structs of [`crate::msg`].
//!
//! The reader never trusts the summary section: it scans the file's records from the start,
//! using each record's length to step to the next, and stops at the first record that does not
//! fit in the file (a writer killed mid-write). A chunk whose contents fail to decompress or fail
//! their CRC is skipped with a [`ChunkWarning`] naming its offset and time range; the scan goes
//! on with the next record. A file that ends with its footer and magic bytes is complete.
//! Decompression and record parsing are mcap's (`ChunkReader`, `parse_record`); only the outer
//! framing is walked here, because that is what lets a damaged chunk be stepped over.

use crate::codec::{decode_topic, to_record};
use crate::error::LogError;
use crate::msg::{Decoded, topic};
use crate::record::{Record, SnapshotRecord};
use mcap::records::{self, Record as McapRecord, op};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// The largest uncompressed chunk the reader accepts, bytes (the writer's chunks hold at most a
/// second or so of records, well under a megabyte).
pub const MAX_CHUNK_BYTES: u64 = 64 << 20;

/// What the scan of a file found.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Recovery {
    /// Messages read from the file.
    pub messages_recovered: u64,
    /// The byte offset at which the scan stopped: the file length for a complete file, else the
    /// start of the first record that was cut off or unreadable.
    pub stopped_at_offset: u64,
    /// Whether the file ended with its footer and magic bytes.
    pub complete: bool,
    /// Why the scan stopped early, for an incomplete file.
    pub reason: Option<String>,
}

/// A chunk that was skipped.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ChunkWarning {
    /// The chunk record's byte offset in the file.
    pub offset: u64,
    /// The log time of the chunk's first message (ns).
    pub start_time_ns: u64,
    /// The log time of the chunk's last message (ns).
    pub end_time_ns: u64,
    /// Why it was skipped.
    pub reason: String,
}

impl std::fmt::Display for ChunkWarning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "skipped chunk at byte offset {} (log time {:.3} s to {:.3} s): {}",
            self.offset,
            self.start_time_ns as f64 * 1e-9,
            self.end_time_ns as f64 * 1e-9,
            self.reason
        )
    }
}

/// A channel of the file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ChannelInfo {
    /// The topic.
    pub topic: String,
    /// The message encoding (`cdr`).
    pub message_encoding: String,
    /// The schema's name, e.g. `sensor_msgs/msg/JointState`.
    pub schema_name: String,
    /// The schema's encoding (`ros2msg`).
    pub schema_encoding: String,
    /// The schema's definition text.
    pub schema_text: String,
}

/// One message, borrowed from the reader.
#[derive(Clone, Copy, Debug)]
pub struct LogMessage<'a> {
    /// The topic.
    pub topic: &'a str,
    /// The log time (ns).
    pub log_time: u64,
    /// The publish time (ns).
    pub publish_time: u64,
    /// The per-channel sequence number.
    pub sequence: u32,
    /// The CDR bytes.
    pub data: &'a [u8],
}

impl LogMessage<'_> {
    /// Decodes the message according to its topic.
    pub fn decode(&self) -> Result<Decoded, LogError> {
        decode_topic(self.topic, self.data)
    }
}

struct MessageRef {
    log_time: u64,
    publish_time: u64,
    sequence: u32,
    channel_id: u16,
    buffer: usize,
    start: usize,
    end: usize,
}

/// An opened log.
pub struct LogReader {
    path: PathBuf,
    metadata: Vec<(String, BTreeMap<String, String>)>,
    channels: HashMap<u16, ChannelInfo>,
    buffers: Vec<Vec<u8>>,
    messages: Vec<MessageRef>,
    recovery: Recovery,
    warnings: Vec<ChunkWarning>,
}

fn read_u64(bytes: &[u8], at: usize) -> Option<u64> {
    let slice = bytes.get(at..at.checked_add(8)?)?;
    Some(u64::from_le_bytes(slice.try_into().ok()?))
}

/// The record kinds the scan reads; the others (summary, indexes, attachments) are skipped
/// unparsed.
const USED: [u8; 6] = [
    op::SCHEMA,
    op::CHANNEL,
    op::MESSAGE,
    op::CHUNK,
    op::METADATA,
    op::FOOTER,
];

/// A cursor over a record's body that checks its length-prefixed fields.
struct Fields<'a> {
    body: &'a [u8],
    at: usize,
}

impl Fields<'_> {
    fn skip(&mut self, n: usize) -> Result<(), String> {
        match self.at.checked_add(n) {
            Some(end) if end <= self.body.len() => {
                self.at = end;
                Ok(())
            }
            _ => Err(format!(
                "a field of {n} bytes at byte {} runs past the record's {} bytes",
                self.at,
                self.body.len()
            )),
        }
    }

    fn len_prefixed(&mut self, width: usize) -> Result<(), String> {
        let bytes = self
            .body
            .get(self.at..self.at + width)
            .ok_or_else(|| format!("a length at byte {} is cut off", self.at))?;
        let mut raw = [0u8; 8];
        raw[..width].copy_from_slice(bytes);
        self.at += width;
        let n = usize::try_from(u64::from_le_bytes(raw)).unwrap_or(usize::MAX);
        self.skip(n)
    }

    /// A map of strings: its byte length, then key and value strings that fill it exactly.
    fn map(&mut self) -> Result<(), String> {
        let start = self.at + 4;
        self.len_prefixed(4)?;
        let end = self.at;
        let mut inner = Fields {
            body: &self.body[start..end],
            at: 0,
        };
        while inner.at < inner.body.len() {
            inner.len_prefixed(4)?;
            inner.len_prefixed(4)?;
        }
        Ok(())
    }
}

/// Checks that every length-prefixed field of a record the scan parses lies inside the
/// record's body. mcap's parser reserves a field's claimed length before it reads the field,
/// so a damaged length in a string or a map could otherwise ask for gigabytes and abort the
/// process (the fuzz target found a chunk whose compression name claimed 3 GB).
fn fields_fit(opcode: u8, body: &[u8]) -> Result<(), String> {
    let mut f = Fields { body, at: 0 };
    match opcode {
        // id; name, encoding; data
        op::SCHEMA => {
            f.skip(2)?;
            f.len_prefixed(4)?;
            f.len_prefixed(4)?;
            f.len_prefixed(4)?;
        }
        // id, schema id; topic, message encoding; metadata
        op::CHANNEL => {
            f.skip(4)?;
            f.len_prefixed(4)?;
            f.len_prefixed(4)?;
            f.map()?;
        }
        // start and end times, uncompressed size and CRC; compression; records
        op::CHUNK => {
            f.skip(28)?;
            f.len_prefixed(4)?;
            f.len_prefixed(8)?;
        }
        // name; metadata
        op::METADATA => {
            f.len_prefixed(4)?;
            f.map()?;
        }
        _ => {}
    }
    Ok(())
}

/// Where and why the scan of a file's records stopped.
struct ScanEnd {
    /// The byte offset: the file length for a complete file, else the start of the first record
    /// that was cut off or unreadable (0 for a file cut inside its magic bytes).
    offset: usize,
    /// Whether the file ended with its footer and magic bytes.
    complete: bool,
    /// Why the scan stopped early, for an incomplete file.
    reason: Option<String>,
}

impl ScanEnd {
    /// A scan that stopped at byte `offset` of an incomplete file, for `reason`.
    fn cut(offset: usize, reason: String) -> Self {
        ScanEnd {
            offset,
            complete: false,
            reason: Some(reason),
        }
    }
}

/// The buffer index messages outside chunks carry until [`Scan::append_loose`] gives them the
/// loose buffer's real index.
const LOOSE: usize = usize::MAX;

/// The opcode and the end (byte offset past the body) of the record at byte `pos`, or why it
/// cannot be framed: its header (opcode and 8-byte length) is cut off, or its body runs past the
/// end of the file.
fn frame(bytes: &[u8], pos: usize) -> Result<(u8, usize), String> {
    let (Some(&opcode), Some(len)) = (bytes.get(pos), read_u64(bytes, pos + 1)) else {
        return Err(format!("record header cut off at byte {pos}"));
    };
    let body_start = pos + 9;
    let available = (bytes.len() - body_start) as u64;
    if len > available {
        return Err(format!(
            "record (opcode {opcode:#04x}) at byte {pos} needs {len} bytes, {available} remain"
        ));
    }
    Ok((opcode, body_start + len as usize))
}

#[derive(Default)]
struct Scan {
    schemas: HashMap<u16, (String, String, String)>,
    channels: HashMap<u16, records::Channel>,
    metadata: Vec<(String, BTreeMap<String, String>)>,
    buffers: Vec<Vec<u8>>,
    messages: Vec<MessageRef>,
    warnings: Vec<ChunkWarning>,
}

impl Scan {
    /// Takes a record found at the top level or inside a chunk.
    fn take(&mut self, record: McapRecord<'_>, buffer: &mut Vec<u8>, buffer_index: usize) {
        match record {
            McapRecord::Schema { header, data } => {
                let text = String::from_utf8_lossy(&data).into_owned();
                self.schemas
                    .insert(header.id, (header.name, header.encoding, text));
            }
            McapRecord::Channel(channel) => {
                self.channels.insert(channel.id, channel);
            }
            McapRecord::Message { header, data } => {
                let start = buffer.len();
                buffer.extend_from_slice(&data);
                self.messages.push(MessageRef {
                    log_time: header.log_time,
                    publish_time: header.publish_time,
                    sequence: header.sequence,
                    channel_id: header.channel_id,
                    buffer: buffer_index,
                    start,
                    end: buffer.len(),
                });
            }
            McapRecord::Metadata(m) => self.metadata.push((m.name, m.metadata)),
            _ => {}
        }
    }

    /// Reads a chunk whole; on any error nothing of it is kept. A chunk that claims more than
    /// [`MAX_CHUNK_BYTES`] uncompressed is refused before anything is allocated for it.
    fn take_chunk(&mut self, offset: u64, header: records::ChunkHeader, data: &[u8], raw: &[u8]) {
        let (start_time_ns, end_time_ns) = (header.message_start_time, header.message_end_time);
        // A damaged header can claim any size; the decompressor would reserve it up front.
        let claimed = header.uncompressed_size;
        let plausible = if header.compression.is_empty() {
            claimed == data.len() as u64
        } else {
            claimed <= MAX_CHUNK_BYTES
        };
        if !plausible {
            self.warnings.push(ChunkWarning {
                offset,
                start_time_ns,
                end_time_ns,
                reason: format!(
                    "chunk claims {claimed} bytes uncompressed from {} stored ({:?})",
                    data.len(),
                    header.compression
                ),
            });
            return;
        }
        // The chunk's records, read by mcap's sans-io reader from the chunk record alone, with
        // no record inside it allowed to be longer than the chunk claims to hold: a damaged
        // record length inside a chunk cannot make it reserve more either.
        let limit = usize::try_from(claimed).unwrap_or(usize::MAX).max(1);
        let mut reader = mcap::sans_io::LinearReader::new_with_options(
            mcap::sans_io::LinearReaderOptions::default()
                .with_skip_start_magic(true)
                .with_skip_end_magic(true)
                .with_validate_chunk_crcs(true)
                .with_record_length_limit(limit),
        );
        let mut input = raw;
        let mut inner: Vec<(u8, Vec<u8>)> = Vec::new();
        let fail = |reason: String, warnings: &mut Vec<ChunkWarning>| {
            warnings.push(ChunkWarning {
                offset,
                start_time_ns,
                end_time_ns,
                reason,
            });
        };
        loop {
            match reader.next_event() {
                None => break,
                Some(Err(e)) => return fail(e.to_string(), &mut self.warnings),
                Some(Ok(mcap::sans_io::LinearReadEvent::ReadRequest(n))) => {
                    let n = n.min(input.len());
                    reader.insert(n).copy_from_slice(&input[..n]);
                    reader.notify_read(n);
                    input = &input[n..];
                }
                Some(Ok(mcap::sans_io::LinearReadEvent::Record { data, opcode })) => {
                    inner.push((opcode, data.to_vec()));
                }
            }
        }
        let mut records = Vec::with_capacity(inner.len());
        for (opcode, data) in &inner {
            if !USED.contains(opcode) {
                continue;
            }
            match fields_fit(*opcode, data)
                .and_then(|()| mcap::parse_record(*opcode, data).map_err(|e| e.to_string()))
            {
                Ok(r) => records.push(r),
                Err(e) => return fail(e, &mut self.warnings),
            }
        }
        let index = self.buffers.len();
        let mut buffer = Vec::new();
        for record in records {
            self.take(record, &mut buffer, index);
        }
        self.buffers.push(buffer);
    }

    /// Walks the file's records after the start magic bytes, each record's length stepping to
    /// the next, and takes what they hold; messages outside chunks go into `loose`. Stops at
    /// the footer or at the first record that is cut off or unreadable.
    fn walk(&mut self, bytes: &[u8], loose: &mut Vec<u8>) -> ScanEnd {
        let magic = mcap::MAGIC;
        if bytes.len() < magic.len() {
            return ScanEnd::cut(0, "file ends inside the magic bytes".to_string());
        }
        let mut pos = magic.len();
        loop {
            if pos == bytes.len() {
                return ScanEnd::cut(pos, "file ends without a footer".to_string());
            }
            let (opcode, end) = match frame(bytes, pos) {
                Ok(framed) => framed,
                Err(reason) => return ScanEnd::cut(pos, reason),
            };
            let body = &bytes[pos + 9..end];
            if !USED.contains(&opcode) {
                // Summary, index and attachment records: the scan rebuilds what it needs.
                pos = end;
                continue;
            }
            match fields_fit(opcode, body)
                .and_then(|()| mcap::parse_record(opcode, body).map_err(|e| e.to_string()))
            {
                Ok(McapRecord::Chunk { header, data }) => {
                    self.take_chunk(pos as u64, header, &data, &bytes[pos..end]);
                }
                Ok(McapRecord::Footer(_)) => {
                    return if bytes.get(end..) == Some(magic) {
                        ScanEnd {
                            offset: bytes.len(),
                            complete: true,
                            reason: None,
                        }
                    } else {
                        ScanEnd::cut(
                            end,
                            "footer not followed by the end magic bytes".to_string(),
                        )
                    };
                }
                Ok(record) => self.take(record, loose, LOOSE),
                Err(e) if opcode == op::CHUNK => {
                    // A chunk whose header is damaged: its length still frames it, so skip it.
                    self.warnings.push(ChunkWarning {
                        offset: pos as u64,
                        start_time_ns: 0,
                        end_time_ns: 0,
                        reason: e.to_string(),
                    });
                }
                Err(e) => {
                    return ScanEnd::cut(pos, format!("unreadable record at byte {pos}: {e}"));
                }
            }
            pos = end;
        }
    }

    /// Appends the buffer of the messages outside chunks after the chunks' buffers, and points
    /// those messages at it.
    fn append_loose(&mut self, loose: Vec<u8>) {
        let loose_slot = self.buffers.len();
        for m in &mut self.messages {
            if m.buffer == LOOSE {
                m.buffer = loose_slot;
            }
        }
        self.buffers.push(loose);
    }

    /// The channels found, each with its topic, encoding and schema (empty when its schema was
    /// never found).
    fn channel_infos(&self) -> HashMap<u16, ChannelInfo> {
        let mut channels = HashMap::new();
        for (id, channel) in &self.channels {
            let (schema_name, schema_encoding, schema_text) = self
                .schemas
                .get(&channel.schema_id)
                .cloned()
                .unwrap_or_default();
            channels.insert(
                *id,
                ChannelInfo {
                    topic: channel.topic.clone(),
                    message_encoding: channel.message_encoding.clone(),
                    schema_name,
                    schema_encoding,
                    schema_text,
                },
            );
        }
        channels
    }
}

impl LogReader {
    /// Opens and scans a log file.
    pub fn open(path: impl AsRef<Path>) -> Result<LogReader, LogError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| LogError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_bytes(&bytes, path)
    }

    /// Scans a log held in memory; `path` only names it in errors.
    pub fn from_bytes(bytes: &[u8], path: impl AsRef<Path>) -> Result<LogReader, LogError> {
        let path = path.as_ref().to_path_buf();
        if bytes.is_empty() {
            return Err(LogError::Empty(path));
        }
        let magic = mcap::MAGIC;
        let magic_len = magic.len().min(bytes.len());
        if bytes[..magic_len] != magic[..magic_len] {
            return Err(LogError::NotMcap(path));
        }
        let mut scan = Scan::default();
        let mut loose = Vec::new();
        let end = scan.walk(bytes, &mut loose);
        scan.append_loose(loose);
        let channels = scan.channel_infos();
        // Messages on a channel that was never defined (its chunk was lost) cannot be named.
        scan.messages
            .retain(|m| channels.contains_key(&m.channel_id));
        scan.messages.sort_by_key(|m| m.log_time);
        let recovery = Recovery {
            messages_recovered: scan.messages.len() as u64,
            stopped_at_offset: end.offset as u64,
            complete: end.complete,
            reason: end.reason,
        };
        Ok(LogReader {
            path,
            metadata: scan.metadata,
            channels,
            buffers: scan.buffers,
            messages: scan.messages,
            recovery,
            warnings: scan.warnings,
        })
    }

    /// The file this reader read.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// What the scan found: how many messages, where it stopped, whether the file was complete.
    pub fn recovery(&self) -> &Recovery {
        &self.recovery
    }

    /// The chunks that were skipped.
    pub fn warnings(&self) -> &[ChunkWarning] {
        &self.warnings
    }

    /// Every metadata record, in file order.
    pub fn all_metadata(&self) -> &[(String, BTreeMap<String, String>)] {
        &self.metadata
    }

    /// The first metadata record called `name`.
    pub fn metadata(&self, name: &str) -> Option<&BTreeMap<String, String>> {
        self.metadata
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, m)| m)
    }

    /// The effective configuration (TOML text) the log was written with.
    pub fn config_toml(&self) -> Option<&str> {
        self.metadata(crate::CONFIG_METADATA)?
            .get("config.toml")
            .map(String::as_str)
    }

    fn name_table(&self, key: &str) -> Vec<String> {
        match self.metadata(crate::LOG_METADATA).and_then(|m| m.get(key)) {
            Some(text) if !text.is_empty() => text.split('\n').map(str::to_string).collect(),
            _ => Vec::new(),
        }
    }

    /// The joint names, in the order of the joint arrays.
    pub fn joint_names(&self) -> Vec<String> {
        self.name_table("joint_names")
    }

    /// The frame names `/tf` records index.
    pub fn frame_names(&self) -> Vec<String> {
        self.name_table("frame_names")
    }

    /// The channels, by id.
    pub fn channels(&self) -> &HashMap<u16, ChannelInfo> {
        &self.channels
    }

    /// Checks that every known topic in the file carries the schema this crate writes (name,
    /// encoding and definition text), so its messages decode as they were meant.
    pub fn verify_schemas(&self) -> Result<(), LogError> {
        let expected = crate::msg::schemas();
        for channel in self.channels.values() {
            let Some((_, want)) = expected.iter().find(|(t, _)| *t == channel.topic) else {
                continue;
            };
            if channel.schema_name != want.name
                || channel.schema_encoding != "ros2msg"
                || channel.message_encoding != "cdr"
                || channel.schema_text != want.text
            {
                return Err(LogError::SchemaMismatch {
                    topic: channel.topic.clone(),
                    expected: want.name.to_string(),
                    found: format!(
                        "{} ({}, {})",
                        channel.schema_name, channel.schema_encoding, channel.message_encoding
                    ),
                });
            }
        }
        Ok(())
    }

    /// The number of messages per topic.
    pub fn topic_counts(&self) -> BTreeMap<String, u64> {
        let mut counts = BTreeMap::new();
        for m in &self.messages {
            if let Some(c) = self.channels.get(&m.channel_id) {
                *counts.entry(c.topic.clone()).or_insert(0) += 1;
            }
        }
        counts
    }

    fn view(&self, m: &MessageRef) -> Option<LogMessage<'_>> {
        let channel = self.channels.get(&m.channel_id)?;
        let data = self.buffers.get(m.buffer)?.get(m.start..m.end)?;
        Some(LogMessage {
            topic: &channel.topic,
            log_time: m.log_time,
            publish_time: m.publish_time,
            sequence: m.sequence,
            data,
        })
    }

    /// Every message in log-time order (file order among equal times).
    pub fn messages(&self) -> impl Iterator<Item = LogMessage<'_>> + '_ {
        self.messages.iter().filter_map(|m| self.view(m))
    }

    /// The messages on one topic in log-time order.
    pub fn messages_on<'a>(&'a self, topic: &'a str) -> impl Iterator<Item = LogMessage<'a>> + 'a {
        self.messages().filter(move |m| m.topic == topic)
    }

    /// Every message that maps back to a [`Record`], decoded, in log-time order.
    ///
    /// The URDF has no record and is left out, and so are topics this crate does not write
    /// (another log's, merged in under a prefix); an undecodable message is an error item.
    pub fn records(&self) -> impl Iterator<Item = Result<(LogMessage<'_>, Record), LogError>> + '_ {
        let frames = self.frame_names();
        self.messages()
            .filter(|m| m.topic != topic::ROBOT_DESCRIPTION)
            .filter_map(move |m| match m.decode() {
                Ok(decoded) => to_record(&decoded, &frames).map(|r| Ok((m, r))),
                Err(LogError::UnknownTopic(_)) => None,
                Err(e) => Some(Err(e)),
            })
    }

    /// The robot model (URDF text) of the first `/robot_description` message.
    pub fn urdf(&self) -> Result<Option<String>, LogError> {
        match self.messages_on(topic::ROBOT_DESCRIPTION).next() {
            Some(m) => match m.decode()? {
                Decoded::String(s) => Ok(Some(s.data)),
                _ => Ok(None),
            },
            None => Ok(None),
        }
    }

    /// The first controller snapshot: the state the file's replay starts from.
    pub fn snapshot(&self) -> Result<Option<SnapshotRecord>, LogError> {
        match self.messages_on(topic::CONTROLLER_SNAPSHOT).next() {
            Some(m) => match to_record(&m.decode()?, &[]) {
                Some(Record::Snapshot(s)) => Ok(Some(s)),
                _ => Err(LogError::Decode(format!(
                    "snapshot at {} ns is longer than a snapshot record holds",
                    m.log_time
                ))),
            },
            None => Ok(None),
        }
    }
}
