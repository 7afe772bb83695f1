//! Properties of the RDT codec over arbitrary input: parsing never panics, every valid packet
//! survives an encode/parse round trip, and only exact lengths parse.

use holder_ft::rdt::{RECORD_LEN, REQUEST_LEN};
use holder_ft::{Calibration, RdtCommand, RdtRecord, RdtRequest};
use proptest::prelude::*;

fn command() -> impl Strategy<Value = RdtCommand> {
    prop_oneof![
        Just(RdtCommand::Stop),
        Just(RdtCommand::Realtime),
        Just(RdtCommand::Buffered),
        Just(RdtCommand::Bias),
    ]
}

proptest! {
    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..80)) {
        let request = RdtRequest::parse(&bytes);
        let record = RdtRecord::parse(&bytes);
        prop_assert_eq!(request.is_ok() && bytes.len() != REQUEST_LEN, false);
        prop_assert_eq!(record.is_ok(), bytes.len() == RECORD_LEN);
    }

    #[test]
    fn records_round_trip(seq in any::<u32>(), ft in any::<u32>(), status in any::<u32>(),
                          counts in any::<[i32; 6]>()) {
        let record = RdtRecord { rdt_sequence: seq, ft_sequence: ft, status, counts };
        let bytes = record.encode();
        prop_assert_eq!(&bytes[0..4], &seq.to_be_bytes());
        prop_assert_eq!(&bytes[32..36], &counts[5].to_be_bytes());
        prop_assert_eq!(RdtRecord::parse(&bytes), Ok(record));
    }

    #[test]
    fn requests_round_trip(command in command(), sample_count in any::<u32>()) {
        let request = RdtRequest { command, sample_count };
        let bytes = request.encode();
        prop_assert_eq!(&bytes[0..2], &[0x12u8, 0x34][..]);
        prop_assert_eq!(RdtRequest::parse(&bytes), Ok(request));
    }

    #[test]
    fn counts_to_si_and_back_is_exact_within_range(
        counts in proptest::array::uniform6(-600_000_000i32..600_000_000),
        cpf in 1.0e3f64..1.0e7,
        cpt in 1.0e3f64..1.0e7,
    ) {
        let cal = Calibration::new(cpf, cpt).unwrap();
        let (f, t) = cal.to_si(&counts);
        prop_assert!(f.iter().chain(&t).all(|v| v.is_finite()));
        prop_assert_eq!(cal.to_counts(f, t), counts);
    }
}
