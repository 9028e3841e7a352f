//! Zenoh's own runtimes on one thread.
//!
//! Zenoh runs its work on five tokio runtimes of its own (`app`, `acc`, `tx`, `rx` with two workers, `net`), six
//! threads, whatever the traffic. The publisher sends a handful of small samples a tick over one link; one thread
//! is plenty for that, and each thread fewer is a thread fewer to wake and switch to (docs/fleet.md, "What it
//! costs", has the measurements).
//!
//! Zenoh takes these settings only from the environment variable `ZENOH_RUNTIME` (RON), read once, when it first
//! uses a runtime; so the daemon sets it before anything of Zenoh runs, unless the user has set it, whose setting
//! then stands.

/// Every Zenoh runtime handed over to `app`, which has one worker.
pub const ONE_THREAD: &str =
    "(app: (worker_threads: 1), acc: (handover: app), tx: (handover: app), rx: (handover: app), net: (handover: app))";

/// Zenoh's variable.
pub const VARIABLE: &str = "ZENOH_RUNTIME";

/// Puts Zenoh's runtimes on one thread unless `ZENOH_RUNTIME` is already set; returns the setting in force.
///
/// Call it while the process has a single thread (before the daemon's runtime starts): changing the environment
/// while another thread may read it is a data race in the C library.
pub fn share_one_thread() -> String {
    match std::env::var(VARIABLE) {
        Ok(setting) => setting,
        Err(_) => {
            std::env::set_var(VARIABLE, ONE_THREAD);
            ONE_THREAD.to_string()
        }
    }
}
