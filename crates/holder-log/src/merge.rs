//! Several logs in one MCAP file, each on its own topics, so a viewer (Foxglove, PlotJuggler)
//! shows them together on one time line: `holder replay --resim` puts a recorded session and its
//! rerun side by side this way.
//!
//! Each part is copied message by message, with its schemas and metadata; the topics of a part
//! with a prefix become `PREFIX/topic` (e.g. `/recorded/controller/state`), its metadata records
//! `PREFIX/name`. A part without a prefix keeps its names, so when that part is a complete
//! controller log the merged file still replays with `holder replay`.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use mcap::records::{MessageHeader, Metadata};

use crate::{LogError, LogReader};

/// One log to merge and the prefix of its topics ("" keeps them).
pub struct MergePart<'a> {
    /// The opened log.
    pub reader: &'a LogReader,
    /// The prefix of its topics and metadata names, e.g. "/recorded"; "" for none.
    pub prefix: &'a str,
}

/// What a merge wrote.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MergeSummary {
    /// Messages written, per part.
    pub messages: Vec<u64>,
    /// Channels written in all.
    pub channels: usize,
}

/// Writes `parts` into one MCAP file at `out` (zstd chunks, with indexes and a summary).
/// Refuses two parts that would write the same topic.
pub fn merge_logs(out: &Path, parts: &[MergePart<'_>]) -> Result<MergeSummary, LogError> {
    let io = |source| LogError::Io {
        path: out.to_path_buf(),
        source,
    };
    let mut topics: HashMap<String, usize> = HashMap::new();
    for (i, part) in parts.iter().enumerate() {
        for channel in part.reader.channels().values() {
            let topic = format!("{}{}", part.prefix, channel.topic);
            if let Some(j) = topics.insert(topic.clone(), i)
                && j != i
            {
                return Err(LogError::Config(format!(
                    "two logs would write the topic {topic}; give them different prefixes"
                )));
            }
        }
    }
    let file = File::create(out).map_err(io)?;
    let mut writer = mcap::WriteOptions::new()
        .profile("ros2")
        .library(concat!("holder-log/", env!("CARGO_PKG_VERSION")))
        .compression(Some(mcap::Compression::Zstd))
        .create(BufWriter::new(file))?;
    let mut summary = MergeSummary {
        messages: Vec::with_capacity(parts.len()),
        channels: 0,
    };
    for part in parts {
        for (name, map) in part.reader.all_metadata() {
            let name = if part.prefix.is_empty() {
                name.clone()
            } else {
                format!("{}/{name}", part.prefix)
            };
            writer.write_metadata(&Metadata {
                name,
                metadata: map.clone(),
            })?;
        }
        // One channel per topic of this part, created in topic order for a stable file.
        let mut by_topic: BTreeMap<&str, u16> = BTreeMap::new();
        for channel in part.reader.channels().values() {
            let schema = writer.add_schema(
                &channel.schema_name,
                &channel.schema_encoding,
                channel.schema_text.as_bytes(),
            )?;
            let id = writer.add_channel(
                schema,
                &format!("{}{}", part.prefix, channel.topic),
                &channel.message_encoding,
                &BTreeMap::new(),
            )?;
            by_topic.insert(channel.topic.as_str(), id);
            summary.channels += 1;
        }
        let mut count = 0u64;
        for m in part.reader.messages() {
            let Some(&channel_id) = by_topic.get(m.topic) else {
                continue;
            };
            writer.write_to_known_channel(
                &MessageHeader {
                    channel_id,
                    sequence: m.sequence,
                    log_time: m.log_time,
                    publish_time: m.publish_time,
                },
                m.data,
            )?;
            count += 1;
        }
        summary.messages.push(count);
    }
    writer.finish()?;
    Ok(summary)
}
