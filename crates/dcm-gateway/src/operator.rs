//! The authorised operator: task requests over Zenoh are signed with the operator's key
//! (`dcm-keys operator`, 32 bytes, mode 0600) the way the robot link signs its frames
//! (HMAC-SHA-256 truncated to 16 bytes, [`dcm_wire::LinkKey`]), with a counter that must grow
//! from one accepted request to the next (no replay). `docs/PROTOCOL.md`, "Operator requests".
//!
//! The signed bytes are `b"dcm-operator-v1\0" | prefix | b"\0" | counter (u64 LE) | body`,
//! where `body` is the request's JSON exactly as sent: the stack's prefix is covered, so a
//! request for one stack cannot be replayed to another that shares the key.

use dcm_wire::{LinkKey, TAG_LEN};
use serde::{Deserialize, Serialize};

use crate::wire::TaskRequest;

const DOMAIN: &[u8] = b"dcm-operator-v1\0";

/// What travels on `tasks/set`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SignedRequest {
    /// Grows with every request of the operator (the remote uses Unix time in us).
    pub counter: u64,
    /// The [`TaskRequest`] as JSON text.
    pub body: String,
    /// The tag, 32 lowercase hex digits.
    pub tag: String,
}

/// Why a request was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Refusal {
    /// The gateway has no operator key: it takes no task requests.
    #[error("no operator key configured on the gateway: task requests are refused")]
    NoKey,
    /// Not a signed request (e.g. a bare task request).
    #[error("unsigned or malformed request: {0}")]
    Unsigned(String),
    /// The tag does not verify (wrong key, or the request was altered).
    #[error("bad tag: not signed by the operator's key, or altered")]
    BadTag,
    /// The counter is not above the last accepted one.
    #[error("replayed: counter {counter} is not above the last accepted {last}")]
    Replayed {
        /// The request's counter.
        counter: u64,
        /// The last accepted counter.
        last: u64,
    },
    /// The tag verified but the body is not a task request.
    #[error("not a task request: {0}")]
    Body(String),
}

/// How many requests were refused, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RefusalCounts {
    /// [`Refusal::NoKey`].
    pub no_key: u64,
    /// [`Refusal::Unsigned`].
    pub unsigned: u64,
    /// [`Refusal::BadTag`].
    pub bad_tag: u64,
    /// [`Refusal::Replayed`].
    pub replayed: u64,
    /// [`Refusal::Body`].
    pub body: u64,
}

fn signed_bytes(prefix: &str, counter: u64, body: &str) -> Vec<u8> {
    let mut b = Vec::with_capacity(DOMAIN.len() + prefix.len() + 9 + body.len());
    b.extend_from_slice(DOMAIN);
    b.extend_from_slice(prefix.as_bytes());
    b.push(0);
    b.extend_from_slice(&counter.to_le_bytes());
    b.extend_from_slice(body.as_bytes());
    b
}

fn hex(tag: &[u8]) -> String {
    tag.iter().map(|b| format!("{b:02x}")).collect()
}

fn unhex(s: &str) -> Option<[u8; TAG_LEN]> {
    if s.len() != 2 * TAG_LEN || !s.is_ascii() {
        return None;
    }
    let mut out = [0u8; TAG_LEN];
    for (i, o) in out.iter_mut().enumerate() {
        *o = u8::from_str_radix(s.get(2 * i..2 * i + 2)?, 16).ok()?;
    }
    Some(out)
}

/// Signs `req` for the stack of `prefix` with `counter`.
pub fn sign(key: &LinkKey, prefix: &str, counter: u64, req: &TaskRequest) -> SignedRequest {
    // Serialising a struct of integers and finite floats cannot fail; a NaN becomes `null`,
    // which the gateway then refuses as not a task request.
    let body = serde_json::to_string(req).unwrap_or_default();
    let tag = hex(&key.tag(&signed_bytes(prefix, counter, &body)));
    SignedRequest { counter, body, tag }
}

/// The gateway's side: checks requests against the operator key and the last accepted
/// counter.
#[derive(Debug)]
pub struct OperatorAuth {
    prefix: String,
    key: Option<LinkKey>,
    last: u64,
    refused: RefusalCounts,
}

impl OperatorAuth {
    /// Checks requests for the stack of `prefix` with `key` (`None`: every request is
    /// refused), accepting only counters above `last` (the last accepted one, kept across
    /// restarts by the caller).
    pub fn new(prefix: &str, key: Option<LinkKey>, last: u64) -> Self {
        Self {
            prefix: prefix.into(),
            key,
            last,
            refused: RefusalCounts::default(),
        }
    }

    /// The last accepted counter.
    pub fn last(&self) -> u64 {
        self.last
    }

    /// Refusals so far.
    pub fn refused(&self) -> RefusalCounts {
        self.refused
    }

    /// Checks one payload of `tasks/set`: the request and its counter, or why it is refused
    /// with the request's id when one could be read (for the answer; an unauthenticated id
    /// is only echoed, never acted on). An accepted counter becomes the new floor.
    pub fn check(&mut self, payload: &[u8]) -> Result<TaskRequest, (u64, Refusal)> {
        let r = self.verify(payload);
        if let Err((_, e)) = &r {
            let c = &mut self.refused;
            match e {
                Refusal::NoKey => c.no_key += 1,
                Refusal::Unsigned(_) => c.unsigned += 1,
                Refusal::BadTag => c.bad_tag += 1,
                Refusal::Replayed { .. } => c.replayed += 1,
                Refusal::Body(_) => c.body += 1,
            }
        }
        r
    }

    fn verify(&mut self, payload: &[u8]) -> Result<TaskRequest, (u64, Refusal)> {
        // The id of whatever JSON arrived, for the answer only.
        let id_of = |text: &str| {
            serde_json::from_str::<serde_json::Value>(text)
                .ok()
                .and_then(|v| v.get("id").and_then(serde_json::Value::as_u64))
                .unwrap_or(0)
        };
        let signed: SignedRequest = match serde_json::from_slice(payload) {
            Ok(s) => s,
            Err(e) => {
                let id = std::str::from_utf8(payload).map_or(0, id_of);
                return Err((id, Refusal::Unsigned(e.to_string())));
            }
        };
        let id = id_of(&signed.body);
        let Some(key) = &self.key else {
            return Err((id, Refusal::NoKey));
        };
        let Some(tag) = unhex(&signed.tag) else {
            return Err((id, Refusal::BadTag));
        };
        if !key.verify(
            &signed_bytes(&self.prefix, signed.counter, &signed.body),
            &tag,
        ) {
            return Err((id, Refusal::BadTag));
        }
        if signed.counter <= self.last {
            return Err((
                id,
                Refusal::Replayed {
                    counter: signed.counter,
                    last: self.last,
                },
            ));
        }
        let req: TaskRequest =
            serde_json::from_str(&signed.body).map_err(|e| (id, Refusal::Body(e.to_string())))?;
        self.last = signed.counter;
        Ok(req)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hmac::{Hmac, Mac};
    use sha2::Sha256;

    const KEY: [u8; 32] = [0x5a; 32];

    fn req() -> TaskRequest {
        TaskRequest {
            id: 9,
            places: vec![[1.0, -2.5], [0.25, 3.0]],
        }
    }

    /// The oracle: HMAC-SHA-256 from the `hmac` crate directly over the documented bytes.
    fn oracle_tag(key: &[u8], prefix: &str, counter: u64, body: &str) -> String {
        let mut m = <Hmac<Sha256> as Mac>::new_from_slice(key).unwrap();
        m.update(b"dcm-operator-v1\0");
        m.update(prefix.as_bytes());
        m.update(&[0]);
        m.update(&counter.to_le_bytes());
        m.update(body.as_bytes());
        m.finalize().into_bytes()[..16]
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect()
    }

    fn payload(s: &SignedRequest) -> Vec<u8> {
        serde_json::to_vec(s).unwrap()
    }

    #[test]
    fn a_request_signed_with_the_operator_key_is_accepted_once() {
        let key = LinkKey::from_bytes(&KEY);
        let s = sign(&key, "lab", 100, &req());
        assert_eq!(s.tag, oracle_tag(&KEY, "lab", 100, &s.body));
        let mut auth = OperatorAuth::new("lab", Some(key.clone()), 0);
        assert_eq!(auth.check(&payload(&s)), Ok(req()));
        assert_eq!(auth.last(), 100);
        // The same bytes again: a replay.
        assert_eq!(
            auth.check(&payload(&s)),
            Err((
                9,
                Refusal::Replayed {
                    counter: 100,
                    last: 100
                }
            ))
        );
        // An older counter, correctly signed: refused too; a newer one is accepted.
        let old = sign(&key, "lab", 99, &req());
        assert!(matches!(
            auth.check(&payload(&old)),
            Err((9, Refusal::Replayed { counter: 99, .. }))
        ));
        let new = sign(&key, "lab", 101, &req());
        assert_eq!(auth.check(&payload(&new)), Ok(req()));
        assert_eq!(auth.refused().replayed, 2);
    }

    #[test]
    fn a_request_built_by_the_oracle_is_accepted() {
        let body = r#"{"id":4,"places":[[0.5,0.5]]}"#.to_string();
        let s = SignedRequest {
            counter: 7,
            tag: oracle_tag(&KEY, "p", 7, &body),
            body,
        };
        let mut auth = OperatorAuth::new("p", Some(LinkKey::from_bytes(&KEY)), 0);
        assert_eq!(
            auth.check(&payload(&s)),
            Ok(TaskRequest {
                id: 4,
                places: vec![[0.5, 0.5]]
            })
        );
    }

    #[test]
    fn unsigned_wrong_key_tampered_and_malformed_requests_are_refused() {
        let key = LinkKey::from_bytes(&KEY);
        let mut auth = OperatorAuth::new("lab", Some(key.clone()), 0);
        // A bare task request (what an unauthorised client would send).
        let bare = serde_json::to_vec(&req()).unwrap();
        assert!(matches!(auth.check(&bare), Err((9, Refusal::Unsigned(_)))));
        // Not JSON at all.
        assert!(matches!(
            auth.check(b"\xff\x00garbage"),
            Err((0, Refusal::Unsigned(_)))
        ));
        // Another key.
        let other = LinkKey::from_bytes(&[0x11; 32]);
        let s = sign(&other, "lab", 5, &req());
        assert_eq!(auth.check(&payload(&s)), Err((9, Refusal::BadTag)));
        // Signed for another stack's prefix.
        let s = sign(&key, "other", 5, &req());
        assert_eq!(auth.check(&payload(&s)), Err((9, Refusal::BadTag)));
        // A tampered place, counter or tag.
        let good = sign(&key, "lab", 5, &req());
        let mut t = good.clone();
        t.body = t.body.replace("-2.5", "-2.0");
        assert_eq!(auth.check(&payload(&t)), Err((9, Refusal::BadTag)));
        let mut t = good.clone();
        t.counter += 1;
        assert_eq!(auth.check(&payload(&t)), Err((9, Refusal::BadTag)));
        let mut t = good.clone();
        t.tag
            .replace_range(0..1, if &t.tag[..1] == "0" { "1" } else { "0" });
        assert_eq!(auth.check(&payload(&t)), Err((9, Refusal::BadTag)));
        let mut t = good.clone();
        t.tag.truncate(10);
        assert_eq!(auth.check(&payload(&t)), Err((9, Refusal::BadTag)));
        // A signed body that is not a task request.
        let body = r#"{"id":3}"#.to_string();
        let s = SignedRequest {
            counter: 6,
            tag: oracle_tag(&KEY, "lab", 6, &body),
            body,
        };
        assert!(matches!(
            auth.check(&payload(&s)),
            Err((3, Refusal::Body(_)))
        ));
        // None of it moved the counter floor; the genuine request still goes through.
        assert_eq!(auth.last(), 0);
        assert_eq!(auth.check(&payload(&good)), Ok(req()));
        let c = auth.refused();
        assert_eq!((c.unsigned, c.bad_tag, c.body, c.replayed), (2, 6, 1, 0));
    }

    #[test]
    fn without_a_key_every_request_is_refused() {
        let key = LinkKey::from_bytes(&KEY);
        let mut auth = OperatorAuth::new("lab", None, 0);
        let s = sign(&key, "lab", 5, &req());
        assert_eq!(auth.check(&payload(&s)), Err((9, Refusal::NoKey)));
        assert_eq!(auth.refused().no_key, 1);
    }
}
