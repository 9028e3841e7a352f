//! Print every frame of a capture file with its decoding: `cargo run -p novatel --example dump FILE`.
fn main() {
    let path = std::env::args().nth(1).expect("usage: dump FILE");
    let bytes = std::fs::read(&path).expect("read");
    let mut f = novatel::Framer::new();
    let mut frames = f.feed(&bytes);
    frames.extend(f.finish());
    for fr in &frames {
        match novatel::decode_frame(fr) {
            Ok(m) => println!("{:?} {:?}", fr.kind(), m),
            Err(e) => println!("{:?} ERROR {e} {:?}", fr.kind(), fr),
        }
    }
    println!("{:?}", f.stats());
}
