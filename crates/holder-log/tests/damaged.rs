//! Damaged logs: files cut at many offsets recover every complete chunk and say where they
//! stopped; a chunk with a flipped byte is skipped with a warning naming its offset; files that
//! are not MCAP, empty or missing give their own errors; garbage never panics.

mod common;

use common::*;
use holder_log::*;
use mcap::records::{Record as McapRecord, op};

/// The top-level records of an MCAP file as `(offset, opcode, total length)`, walked by hand
/// from the specification: 8 magic bytes, then opcode (1 byte) and length (u64 LE) per record.
fn top_level_records(bytes: &[u8]) -> Vec<(usize, u8, usize)> {
    let mut out = Vec::new();
    let mut pos = 8;
    while pos + 9 <= bytes.len() {
        let len = u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().unwrap()) as usize;
        out.push((pos, bytes[pos], 9 + len));
        if bytes[pos] == op::FOOTER {
            break;
        }
        pos += 9 + len;
    }
    out
}

/// The number of messages in the chunk record at `offset`, counted by mcap's own chunk reader.
fn messages_in_chunk(bytes: &[u8], offset: usize, len: usize) -> u64 {
    let record = mcap::parse_record(op::CHUNK, &bytes[offset + 9..offset + len]).expect("chunk");
    let McapRecord::Chunk { header, data } = record else {
        panic!("not a chunk")
    };
    mcap::read::ChunkReader::new(header, &data)
        .expect("reader")
        .filter(|r| matches!(r, Ok(McapRecord::Message { .. })))
        .count() as u64
}

fn sample_log() -> (tempfile::TempDir, Vec<u8>) {
    let dir = tempfile::tempdir().expect("temp dir");
    let mut c = config(dir.path(), "damaged");
    c.chunk_max_bytes = 16 * 1024;
    let (_, summary) = write_log(c, 1500, 11);
    let bytes = std::fs::read(&summary.files[0]).expect("read");
    (dir, bytes)
}

#[test]
fn a_file_cut_anywhere_recovers_the_complete_chunks_before_the_cut() {
    let (_dir, bytes) = sample_log();
    let records = top_level_records(&bytes);
    let chunks: Vec<_> = records.iter().filter(|r| r.1 == op::CHUNK).collect();
    assert!(chunks.len() > 10, "only {} chunks", chunks.len());

    // Cuts mid-chunk, right at a chunk boundary, inside a record header and in the summary.
    let k = chunks.len() / 2;
    let (mid_off, _, mid_len) = *chunks[k];
    let cuts = [
        (mid_off + mid_len / 2, mid_off, "in the middle of a chunk"),
        (mid_off + 5, mid_off, "inside a chunk's record header"),
        (mid_off, mid_off, "exactly at a chunk boundary"),
        (
            chunks[2].0 + 20,
            chunks[2].0,
            "inside the header fields of the first chunk after the preamble",
        ),
    ];
    for (cut, stop_expected, what) in cuts {
        let expected: u64 = chunks
            .iter()
            .filter(|c| c.0 + c.2 <= cut)
            .map(|c| messages_in_chunk(&bytes, c.0, c.2))
            .sum();
        let reader = LogReader::from_bytes(&bytes[..cut], "cut.mcap").expect("recovers");
        let rec = reader.recovery();
        assert!(!rec.complete, "{what}");
        assert_eq!(rec.messages_recovered, expected, "{what}");
        assert_eq!(rec.stopped_at_offset, stop_expected as u64, "{what}");
        assert!(rec.reason.is_some(), "{what}");
        // The preamble survives any cut after it.
        assert!(reader.urdf().expect("decodes").is_some(), "{what}");
        assert!(reader.snapshot().expect("decodes").is_some(), "{what}");
    }

    // mcap's own streaming reader agrees on the mid-chunk cut: it yields the same messages
    // before failing.
    let cut = mid_off + mid_len / 2;
    let theirs = mcap::MessageStream::new_with_options(
        &bytes[..cut],
        mcap::read::Options::IgnoreEndMagic.into(),
    )
    .expect("stream")
    .take_while(|m| m.is_ok())
    .count() as u64;
    let ours = LogReader::from_bytes(&bytes[..cut], "cut.mcap").expect("recovers");
    assert_eq!(ours.recovery().messages_recovered, theirs);

    // Cut in the summary section: every message is there, but the file is incomplete.
    let data_end = records
        .iter()
        .find(|r| r.1 == op::DATA_END)
        .expect("data end")
        .0;
    let total = LogReader::from_bytes(&bytes, "whole.mcap").expect("opens");
    let in_summary = LogReader::from_bytes(&bytes[..data_end + 40], "cut.mcap").expect("recovers");
    assert_eq!(
        in_summary.recovery().messages_recovered,
        total.recovery().messages_recovered
    );
    assert!(!in_summary.recovery().complete);

    // Inside the start magic and inside the header record: nothing, but no error either.
    for cut in [4, 8 + 3] {
        let r = LogReader::from_bytes(&bytes[..cut], "cut.mcap").expect("recovers");
        assert_eq!(r.recovery().messages_recovered, 0);
        assert!(!r.recovery().complete);
    }
}

#[test]
fn a_flipped_byte_skips_its_chunk_with_a_warning_and_the_rest_reads() {
    let (_dir, mut bytes) = sample_log();
    let whole = LogReader::from_bytes(&bytes, "whole.mcap").expect("opens");
    let records = top_level_records(&bytes);
    let chunks: Vec<_> = records
        .iter()
        .filter(|r| r.1 == op::CHUNK)
        .copied()
        .collect();
    let (off, _, len) = chunks[chunks.len() / 3];
    let lost = messages_in_chunk(&bytes, off, len);
    assert!(lost > 0);
    // Well past the chunk header, inside the compressed records.
    bytes[off + len * 2 / 3] ^= 0x5A;

    let reader = LogReader::from_bytes(&bytes, "flipped.mcap").expect("opens");
    let warnings = reader.warnings();
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert_eq!(warnings[0].offset, off as u64);
    assert!(warnings[0].start_time_ns > 0 && warnings[0].end_time_ns >= warnings[0].start_time_ns);
    let text = warnings[0].to_string();
    assert!(text.contains(&format!("offset {off}")), "{text}");
    assert!(reader.recovery().complete);
    assert_eq!(
        reader.recovery().messages_recovered,
        whole.recovery().messages_recovered - lost
    );
    // The records on both sides of the hole decode.
    assert!(reader.records().all(|r| r.is_ok()));
}

#[test]
fn not_mcap_empty_and_missing_files_have_their_own_errors() {
    let dir = tempfile::tempdir().expect("temp dir");
    let empty = dir.path().join("empty.mcap");
    std::fs::write(&empty, b"").expect("write");
    assert!(matches!(LogReader::open(&empty), Err(LogError::Empty(_))));

    let text = dir.path().join("config.toml");
    std::fs::write(&text, b"[controller]\nlevel = \"servo\"\n").expect("write");
    let err = LogReader::open(&text).err().expect("refused");
    assert!(matches!(err, LogError::NotMcap(_)));
    assert!(err.to_string().contains("not an MCAP file"), "{err}");

    let missing = dir.path().join("missing.mcap");
    assert!(matches!(
        LogReader::open(&missing),
        Err(LogError::Io { .. })
    ));
}

#[test]
fn garbage_after_the_magic_never_panics() {
    let mut g = Gen::new(99);
    for round in 0..500 {
        let len = (g.next_u64() % 400) as usize;
        let mut bytes = mcap::MAGIC.to_vec();
        bytes.extend((0..len).map(|_| g.next_u64() as u8));
        if round % 2 == 0 && bytes.len() > 9 {
            // A plausible opcode with a small length, so parsing goes deeper.
            bytes[8] = (g.next_u64() % 16) as u8;
            let small = (g.next_u64() % 64).to_le_bytes();
            let end = 17.min(bytes.len());
            bytes[9..end].copy_from_slice(&small[..end - 9]);
        }
        let _ = LogReader::from_bytes(&bytes, "garbage.mcap");
    }
}
