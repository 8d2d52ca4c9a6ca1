//! SeqTracker against brute-force oracles, including wrap-around and reordering.

use dcm_wire::{RxCounters, SeqTracker, SeqVerdict, seq_newer};
use proptest::prelude::*;

/// Oracle for RFC 1982 "newer": search for the smallest forward step k >= 1 with b + k == a in
/// the integers modulo 2^32 using 64-bit arithmetic, and call `a` newer iff k < 2^31.
fn newer_oracle(a: u32, b: u32) -> bool {
    let m = 1i64 << 32;
    let k = (i64::from(a) - i64::from(b)).rem_euclid(m);
    (1..(1i64 << 31)).contains(&k)
}

#[derive(Debug, Clone)]
enum Op {
    /// Send the next packet after skipping `skip` numbers.
    Next { skip: u8 },
    /// Re-deliver the newest sent packet.
    Duplicate,
    /// Deliver a packet `back` numbers older than the newest sent.
    Late { back: u16 },
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        4 => (0u8..6).prop_map(|skip| Op::Next { skip }),
        1 => Just(Op::Duplicate),
        1 => (1u16..2000).prop_map(|back| Op::Late { back }),
    ]
}

fn start() -> impl Strategy<Value = u32> {
    prop_oneof![
        any::<u32>(),
        (0u32..64).prop_map(|d| u32::MAX - d),
        (0u32..64).prop_map(|d| (1u32 << 31) - 32 + d),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]

    #[test]
    fn newer_matches_oracle(a in any::<u32>(), b in any::<u32>(), d in any::<u32>()) {
        prop_assert_eq!(seq_newer(a, b), newer_oracle(a, b));
        let c = b.wrapping_add(d);
        prop_assert_eq!(seq_newer(c, b), newer_oracle(c, b));
        // Antisymmetry except at distance 0 and 2^31.
        if d != 0 && d != 1 << 31 {
            prop_assert!(seq_newer(c, b) != seq_newer(b, c));
        }
    }

    /// Packets are numbers on an unbounded integer line (start + offset, offsets far below 2^31);
    /// the wire carries them modulo 2^32. Truth: accept iff larger than every accepted number;
    /// lost = the gap to the previous accepted one.
    #[test]
    fn tracker_matches_unwrapped_oracle(start in start(), ops in prop::collection::vec(op(), 1..300)) {
        let mut tracker = SeqTracker::new();
        let mut counters = RxCounters::default();
        let mut newest_sent: i64 = i64::from(start) - 1;
        let mut newest_accepted: Option<i64> = None;
        let mut expected_lost = 0u64;
        let (mut expected_dup, mut expected_old) = (0u64, 0u64);
        for op in ops {
            let value = match op {
                Op::Next { skip } => { newest_sent += 1 + i64::from(skip); newest_sent }
                Op::Duplicate => newest_sent,
                Op::Late { back } => newest_sent - i64::from(back),
            };
            let wire = (value.rem_euclid(1i64 << 32)) as u32;
            let verdict = tracker.check(wire);
            counters.record_seq(verdict);
            let expected = match newest_accepted {
                None => SeqVerdict::Accepted { lost: 0 },
                Some(n) if value > n => SeqVerdict::Accepted { lost: (value - n - 1) as u32 },
                Some(n) if value == n => SeqVerdict::Duplicate,
                Some(_) => SeqVerdict::Old,
            };
            prop_assert_eq!(verdict, expected, "value {} wire {}", value, wire);
            match expected {
                SeqVerdict::Accepted { lost } => {
                    newest_accepted = Some(value);
                    expected_lost += u64::from(lost);
                }
                SeqVerdict::Duplicate => expected_dup += 1,
                SeqVerdict::Old => expected_old += 1,
            }
        }
        prop_assert_eq!(counters.lost, expected_lost);
        prop_assert_eq!((counters.duplicate, counters.old), (expected_dup, expected_old));
    }
}

#[test]
fn wrap_around_cases() {
    let mut t = SeqTracker::new();
    assert_eq!(t.check(u32::MAX - 1), SeqVerdict::Accepted { lost: 0 });
    assert_eq!(t.check(u32::MAX), SeqVerdict::Accepted { lost: 0 });
    assert_eq!(t.check(0), SeqVerdict::Accepted { lost: 0 });
    assert_eq!(t.check(u32::MAX), SeqVerdict::Old);
    assert_eq!(t.check(0), SeqVerdict::Duplicate);
    assert_eq!(t.check(3), SeqVerdict::Accepted { lost: 2 });

    let mut t = SeqTracker::new();
    t.check(u32::MAX - 1);
    assert_eq!(t.check(1), SeqVerdict::Accepted { lost: 2 });
}

#[test]
fn half_range_jumps() {
    let mut t = SeqTracker::new();
    t.check(0);
    assert_eq!(
        t.check(1 << 31),
        SeqVerdict::Old,
        "distance 2^31 is undefined: rejected"
    );
    assert_eq!(
        t.check((1 << 31) - 1),
        SeqVerdict::Accepted {
            lost: (1 << 31) - 2
        }
    );
    assert_eq!(t.check(0), SeqVerdict::Old);
    t.reset();
    assert_eq!(t.check(0), SeqVerdict::Accepted { lost: 0 });
}

#[test]
fn reorder_window() {
    let mut t = SeqTracker::new();
    let arrivals = [10u32, 12, 11, 13, 13, 9, 20];
    let expected = [
        SeqVerdict::Accepted { lost: 0 },
        SeqVerdict::Accepted { lost: 1 },
        SeqVerdict::Old,
        SeqVerdict::Accepted { lost: 0 },
        SeqVerdict::Duplicate,
        SeqVerdict::Old,
        SeqVerdict::Accepted { lost: 6 },
    ];
    for (seq, exp) in arrivals.iter().zip(expected) {
        assert_eq!(t.check(*seq), exp, "seq {seq}");
    }
}
