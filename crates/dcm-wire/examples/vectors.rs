//! Prints the v2 test vectors of docs/PROTOCOL.md section 7 in the document's format
//! (`cargo run -p dcm-wire --example vectors`). The test `doc_vectors` checks the document
//! against the codec, so the output here only helps writing the document.

#[path = "../tests/vectors/mod.rs"]
mod vectors;

use dcm_wire::{LinkKey, MAX_PACKET, TAG_LEN, encode_v2};

fn hex(b: &[u8], sep: &str) -> String {
    b.iter()
        .map(|x| format!("{x:02x}"))
        .collect::<Vec<_>>()
        .join(sep)
}

fn main() {
    let kb = vectors::key_bytes();
    let key = LinkKey::from_bytes(&kb);
    for v in vectors::vectors() {
        let mut buf = [0u8; MAX_PACKET];
        let Ok(n) = encode_v2(&v.packet, v.dir, v.session, &key, &mut buf) else {
            eprintln!("{}: does not encode", v.name);
            continue;
        };
        let frame = &buf[..n];
        println!("vector {}", v.name);
        println!("key    {}", hex(&kb, ""));
        println!("frame  {}", hex(frame, " "));
        println!("tag    {}", hex(&frame[n - TAG_LEN..], " "));
        println!();
    }
}
