fn main() {
    eprintln!("locd: not built yet");
    std::process::exit(2);
}
