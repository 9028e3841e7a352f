fn main() {
    eprintln!("locd-emu: not built yet");
    std::process::exit(2);
}
