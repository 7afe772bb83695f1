//! Regression: a chunk header whose uncompressed size was damaged (found by the MCAP fuzz
//! target's stable run) made the decompressor reserve that many bytes up front, and the process
//! aborted on a failed allocation of about 10^18 bytes. The reader now refuses a chunk that
//! claims more than `MAX_CHUNK_BYTES`, or, uncompressed, a size other than its data's, with a
//! warning, and reads the rest of the file.

mod common;

use common::*;
use holder_log::*;
use mcap::records::op;

#[test]
fn a_chunk_claiming_an_absurd_size_is_skipped_with_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = config(dir.path(), "claim");
    c.chunk_max_bytes = 16 * 1024;
    let (_, summary) = write_log(c, 600, 5);
    let bytes = std::fs::read(&summary.files[0]).unwrap();
    let clean = LogReader::from_bytes(&bytes, "clean.mcap").unwrap();
    let all = clean.records().count();
    // Walk the top-level records (8 magic bytes, then opcode and u64 length each) to the third
    // chunk; its body starts with start time, end time, then the uncompressed size.
    let mut pos = 8;
    let mut chunks = 0;
    loop {
        if bytes[pos] == op::CHUNK {
            chunks += 1;
            if chunks == 3 {
                break;
            }
        }
        let len = u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().unwrap()) as usize;
        pos += 9 + len;
    }
    let size_at = pos + 9 + 16;
    for claim in [u64::MAX / 16, MAX_CHUNK_BYTES + 1] {
        let mut damaged = bytes.clone();
        damaged[size_at..size_at + 8].copy_from_slice(&claim.to_le_bytes());
        let reader = LogReader::from_bytes(&damaged, "damaged.mcap").expect("opens");
        let warning = reader.warnings().first().expect("a warning");
        assert_eq!(warning.offset, pos as u64);
        assert!(warning.reason.contains("claims"), "{}", warning.reason);
        let left = reader.records().count();
        assert!(left > 0 && left < all, "{left} of {all} records read");
    }
}

/// Regression (found by the `mcap` fuzz target under libFuzzer): a chunk whose compression
/// name claimed 3 GB made the parser reserve that much before reading it, and the process was
/// killed out of memory. So did any damaged string or map length in a record. The reader now
/// checks every length-prefixed field against its record first: the chunk is skipped with a
/// warning and the rest of the file reads.
#[test]
fn a_damaged_field_length_inside_a_record_is_a_warning_not_an_allocation() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = config(dir.path(), "field");
    c.chunk_max_bytes = 16 * 1024;
    let (_, summary) = write_log(c, 600, 5);
    let bytes = std::fs::read(&summary.files[0]).unwrap();
    let all = LogReader::from_bytes(&bytes, "clean.mcap")
        .unwrap()
        .records()
        .count();
    let mut pos = 8;
    let mut chunks = 0;
    loop {
        if bytes[pos] == op::CHUNK {
            chunks += 1;
            if chunks == 2 {
                break;
            }
        }
        let len = u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().unwrap()) as usize;
        pos += 9 + len;
    }
    // The compression name's length follows the two times, the size and the CRC.
    let name_len_at = pos + 9 + 28;
    let mut damaged = bytes.clone();
    damaged[name_len_at..name_len_at + 4].copy_from_slice(&3_177_314_999u32.to_le_bytes());
    let reader = LogReader::from_bytes(&damaged, "damaged.mcap").expect("opens");
    let warning = reader.warnings().first().expect("a warning");
    assert_eq!(warning.offset, pos as u64);
    assert!(warning.reason.contains("runs past"), "{}", warning.reason);
    let left = reader.records().count();
    assert!(left > 0 && left < all, "{left} of {all} records read");
}
