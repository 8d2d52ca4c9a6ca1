//! The v2 replay window against an oracle, over random orderings of a sender's packets
//! (reordering, duplicates, replays, reboots with a higher session): every `(session, seq)` is
//! accepted at most once, the accepted ones are strictly increasing, and an accepted packet is
//! exactly one newer than everything accepted before it.

use std::collections::HashSet;

use dcm_wire::{ReplayVerdict, ReplayWindow};
use proptest::prelude::*;

fn stream() -> impl Strategy<Value = Vec<(u32, u32)>> {
    // A sender with up to 3 reboots (sessions increase), each session a run of sequence
    // numbers, shuffled and with some packets delivered twice.
    (
        prop::collection::vec((1u32..4, 0u32..40), 1..4),
        any::<u32>(),
    )
        .prop_flat_map(|(sessions, base)| {
            let mut sent = vec![];
            let mut s = base / 2;
            for (step, count) in sessions {
                s = s.saturating_add(step);
                for q in 0..count {
                    sent.push((s, q));
                }
            }
            let n = sent.len();
            (
                Just(sent).prop_shuffle(),
                prop::collection::vec(0..n.max(1), 0..10),
            )
        })
        .prop_map(|(mut order, dups)| {
            for d in dups {
                if let Some(&p) = order.get(d) {
                    order.push(p);
                }
            }
            order
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn window_matches_the_lexicographic_oracle(order in stream()) {
        let mut w = ReplayWindow::new();
        let mut newest: Option<(u32, u32)> = None;
        let mut accepted = HashSet::new();
        for (s, q) in order {
            let v = w.accept(s, q);
            let oracle_accept = newest.is_none_or(|n| (s, q) > n);
            prop_assert_eq!(v.is_accepted(), oracle_accept, "{:?} after {:?}", (s, q), newest);
            if oracle_accept {
                prop_assert!(accepted.insert((s, q)), "accepted twice");
                newest = Some((s, q));
            } else {
                let n = newest.unwrap();
                let expected = if s < n.0 {
                    ReplayVerdict::OldSession
                } else if q == n.1 {
                    ReplayVerdict::Duplicate
                } else {
                    ReplayVerdict::Old
                };
                prop_assert_eq!(v, expected);
            }
            prop_assert_eq!(w.newest(), newest);
        }
    }
}
