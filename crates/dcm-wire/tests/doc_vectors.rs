//! The v2 test vectors of docs/PROTOCOL.md, parsed out of the document itself and checked
//! against the codec, so the document cannot drift from the code.

mod vectors;

use dcm_wire::{DecodeError, LinkKey, MAX_PACKET, TAG_LEN, decode_v2, encode_v2};
use hmac::{Hmac, Mac};
use sha2::Sha256;

struct DocVector {
    name: String,
    key: Vec<u8>,
    frame: Vec<u8>,
    tag: Vec<u8>,
}

fn unhex(s: &str) -> Vec<u8> {
    let digits: String = s.chars().filter(|c| !c.is_whitespace()).collect();
    assert!(digits.len().is_multiple_of(2), "odd hex: {s}");
    (0..digits.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&digits[i..i + 2], 16).expect("hex digit"))
        .collect()
}

/// Every `vector <name>` block of the document: the `key`, `frame` and `tag` lines after it.
fn doc_vectors() -> Vec<DocVector> {
    let doc = include_str!("../../../docs/PROTOCOL.md");
    let mut out: Vec<DocVector> = vec![];
    for line in doc.lines() {
        let line = line.trim();
        if let Some(name) = line.strip_prefix("vector ") {
            out.push(DocVector {
                name: name.trim().to_string(),
                key: vec![],
                frame: vec![],
                tag: vec![],
            });
        } else if let Some(v) = out.last_mut() {
            if let Some(h) = line.strip_prefix("key ") {
                v.key = unhex(h);
            } else if let Some(h) = line.strip_prefix("frame ") {
                v.frame = unhex(h);
            } else if let Some(h) = line.strip_prefix("tag ") {
                v.tag = unhex(h);
            }
        }
    }
    out
}

#[test]
fn every_vector_of_the_document_matches_the_codec() {
    let doc = doc_vectors();
    let expected = vectors::vectors();
    let names: Vec<&str> = doc.iter().map(|v| v.name.as_str()).collect();
    let want: Vec<&str> = expected.iter().map(|v| v.name).collect();
    assert_eq!(names, want, "PROTOCOL.md's vectors");
    for (d, e) in doc.iter().zip(&expected) {
        let key_bytes: [u8; 32] = d.key.as_slice().try_into().expect("32-byte key");
        assert_eq!(key_bytes, vectors::key_bytes(), "{}: key", d.name);
        let key = LinkKey::from_bytes(&key_bytes);
        // The document's frame decodes to the expected packet ...
        assert_eq!(
            decode_v2(&d.frame, &key),
            Ok((e.packet.clone(), e.dir, e.session)),
            "{}",
            d.name
        );
        // ... the codec writes exactly the document's bytes ...
        let mut buf = [0u8; MAX_PACKET];
        let n = encode_v2(&e.packet, e.dir, e.session, &key, &mut buf).expect("encodes");
        assert_eq!(&buf[..n], d.frame.as_slice(), "{}: frame", d.name);
        // ... and the tag line is the frame's last 16 bytes and HMAC-SHA-256 of the rest,
        // computed here with the plain RustCrypto API (any key length), not the codec.
        assert_eq!(d.tag.len(), TAG_LEN);
        assert_eq!(&d.frame[n - TAG_LEN..], d.tag.as_slice(), "{}: tag", d.name);
        let mut mac = Hmac::<Sha256>::new_from_slice(&d.key).expect("any key length");
        mac.update(&d.frame[..n - TAG_LEN]);
        let full = mac.finalize().into_bytes();
        assert_eq!(&full[..TAG_LEN], d.tag.as_slice(), "{}: HMAC", d.name);
        // A wrong key is refused.
        let other = LinkKey::from_bytes(&[0xAA; 32]);
        assert_eq!(decode_v2(&d.frame, &other), Err(DecodeError::BadTag));
    }
}
