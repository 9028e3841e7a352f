//! Getting the listening sockets: from systemd (socket activation) or by binding the configured path.
//!
//! A socket locd binds itself is guarded: an exclusive lock on `<socket>.lock` means a second daemon on the same
//! path fails with a clear message instead of stealing the socket; a stale socket left by a crash is removed; the
//! socket gets the configured mode and group; and it is removed again when the [`UnixSocket`] is dropped. A socket
//! passed in by systemd is never unlinked (systemd.socket(5)).

use super::ServerConfig;
use std::fs::File;
use std::io;
use std::os::fd::{FromRawFd, OwnedFd};
use std::os::unix::fs::{FileTypeExt, PermissionsExt};
use std::path::{Path, PathBuf};
use tokio::net::{TcpListener, UnixListener};

#[derive(Debug, thiserror::Error)]
pub enum ListenError {
    #[error("another locd is already running on {socket} (it holds {lock})")]
    AlreadyRunning { socket: PathBuf, lock: PathBuf },
    #[error("{socket} is in use: something is accepting connections on it; stop it first")]
    InUse { socket: PathBuf },
    #[error("{socket} exists and is not a socket; refusing to replace it")]
    NotASocket { socket: PathBuf },
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: io::Error },
    #[error("group {0:?} does not exist (in /etc/group)")]
    NoSuchGroup(String),
    #[error("socket passed by systemd (fd {fd}) is not a Unix stream socket: {source}")]
    BadActivatedSocket { fd: i32, source: io::Error },
    #[error("tcp {addr}: {source}")]
    Tcp {
        addr: std::net::SocketAddr,
        source: io::Error,
    },
}

fn io_err(path: &Path) -> impl FnOnce(io::Error) -> ListenError + '_ {
    move |source| ListenError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// The Unix listener and, if locd bound it, what to clean up.
pub struct UnixSocket {
    pub listener: UnixListener,
    /// Where it is, for logs.
    pub path: PathBuf,
    /// True when systemd passed the socket in.
    pub activated: bool,
    owned: Option<OwnedPath>,
}

/// A socket path locd created, with its lock; both are removed on drop.
struct OwnedPath {
    socket: PathBuf,
    lock_path: PathBuf,
    _lock: File,
}

impl Drop for OwnedPath {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.socket);
        let _ = std::fs::remove_file(&self.lock_path);
    }
}

/// Every listener the server accepts on.
pub struct Listeners {
    pub unix: UnixSocket,
    pub tcp: Option<TcpListener>,
}

impl Listeners {
    /// Takes the socket systemd passed in, or binds `config.socket`; binds the TCP listener if configured.
    /// Must run inside the tokio runtime.
    pub async fn acquire(config: &ServerConfig) -> Result<Listeners, ListenError> {
        let unix = match activated_socket()? {
            Some(unix) => unix,
            None => bind_path(config)?,
        };
        let tcp = match config.tcp {
            Some(addr) => Some(
                TcpListener::bind(addr)
                    .await
                    .map_err(|source| ListenError::Tcp { addr, source })?,
            ),
            None => None,
        };
        Ok(Listeners { unix, tcp })
    }
}

/// The first socket passed by systemd (`LISTEN_FDS`, checked against our pid by sd-notify), if any.
fn activated_socket() -> Result<Option<UnixSocket>, ListenError> {
    let Ok(mut fds) = sd_notify::listen_fds() else {
        return Ok(None);
    };
    let Some(fd) = fds.next() else {
        return Ok(None);
    };
    // SAFETY: systemd hands the process fds 3.. for its own use (LISTEN_PID is ours); nothing else owns them.
    let owned = unsafe { OwnedFd::from_raw_fd(fd) };
    let std_listener = std::os::unix::net::UnixListener::from(owned);
    let bad = |source| ListenError::BadActivatedSocket { fd, source };
    let path = std_listener
        .local_addr()
        .map_err(bad)?
        .as_pathname()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("(unnamed)"));
    std_listener.set_nonblocking(true).map_err(bad)?;
    let listener = UnixListener::from_std(std_listener).map_err(bad)?;
    Ok(Some(UnixSocket {
        listener,
        path,
        activated: true,
        owned: None,
    }))
}

fn lock_path(socket: &Path) -> PathBuf {
    let mut name = socket.as_os_str().to_owned();
    name.push(".lock");
    PathBuf::from(name)
}

fn bind_path(config: &ServerConfig) -> Result<UnixSocket, ListenError> {
    let socket = config.socket.clone();
    if let Some(dir) = socket.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    }
    let lock_path = lock_path(&socket);
    let lock = File::options()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&lock_path)
        .map_err(io_err(&lock_path))?;
    match rustix::fs::flock(&lock, rustix::fs::FlockOperation::NonBlockingLockExclusive) {
        Ok(()) => {}
        Err(rustix::io::Errno::WOULDBLOCK) => {
            return Err(ListenError::AlreadyRunning {
                socket,
                lock: lock_path,
            });
        }
        Err(e) => return Err(io_err(&lock_path)(e.into())),
    }
    match std::fs::symlink_metadata(&socket) {
        Ok(meta) if meta.file_type().is_socket() => {
            // Someone (a socket-activated locd, or another program) may be serving it without our lock.
            if std::os::unix::net::UnixStream::connect(&socket).is_ok() {
                return Err(ListenError::InUse { socket });
            }
            tracing::info!("removing stale socket {}", socket.display());
            std::fs::remove_file(&socket).map_err(io_err(&socket))?;
        }
        Ok(_) => return Err(ListenError::NotASocket { socket }),
        Err(e) if e.kind() == io::ErrorKind::NotFound => {}
        Err(e) => return Err(io_err(&socket)(e)),
    }
    let listener = UnixListener::bind(&socket).map_err(io_err(&socket))?;
    // From here on the path is ours: removed on every exit path, including the errors below.
    let owned = OwnedPath {
        socket: socket.clone(),
        lock_path,
        _lock: lock,
    };
    std::fs::set_permissions(&socket, std::fs::Permissions::from_mode(config.mode)).map_err(io_err(&socket))?;
    if let Some(group) = &config.group {
        let gid = resolve_group(group)?;
        std::os::unix::fs::chown(&socket, None, Some(gid)).map_err(io_err(&socket))?;
    }
    Ok(UnixSocket {
        listener,
        path: socket,
        activated: false,
        owned: Some(owned),
    })
}

/// A group name (looked up in /etc/group) or a numeric gid.
pub fn resolve_group(group: &str) -> Result<u32, ListenError> {
    if let Ok(gid) = group.parse::<u32>() {
        return Ok(gid);
    }
    let text = std::fs::read_to_string("/etc/group").map_err(io_err(Path::new("/etc/group")))?;
    group_id_in(&text, group).ok_or_else(|| ListenError::NoSuchGroup(group.to_string()))
}

fn group_id_in(etc_group: &str, name: &str) -> Option<u32> {
    etc_group.lines().find_map(|line| {
        let mut fields = line.split(':');
        let n = fields.next()?;
        let _password = fields.next()?;
        let gid = fields.next()?;
        (n == name).then(|| gid.parse().ok()).flatten()
    })
}

impl UnixSocket {
    /// True when locd created the path (and will remove it).
    pub fn owns_path(&self) -> bool {
        self.owned.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn group_lookup() {
        let etc = "root:x:0:\ndialout:x:20:alice\nlocd-clients:x:998:bob,carol\n";
        assert_eq!(group_id_in(etc, "dialout"), Some(20));
        assert_eq!(group_id_in(etc, "locd-clients"), Some(998));
        assert_eq!(group_id_in(etc, "locd"), None);
        assert_eq!(resolve_group("1234").unwrap(), 1234);
    }

    fn config_in(dir: &Path) -> ServerConfig {
        ServerConfig {
            socket: dir.join("sub").join("locd.sock"),
            mode: 0o640,
            ..ServerConfig::default()
        }
    }

    #[tokio::test]
    async fn binds_with_mode_refuses_a_second_and_cleans_up() {
        let dir = std::env::temp_dir().join(format!("locd-listener-{}", std::process::id()));
        let config = config_in(&dir);
        let first = bind_path(&config).unwrap();
        let meta = std::fs::metadata(&config.socket).unwrap();
        assert!(meta.file_type().is_socket());
        assert_eq!(meta.permissions().mode() & 0o777, 0o640);
        assert!(first.owns_path());
        let second = bind_path(&config);
        assert!(
            matches!(second, Err(ListenError::AlreadyRunning { .. })),
            "{:?}",
            second.err()
        );
        drop(first);
        assert!(!config.socket.exists());
        assert!(!lock_path(&config.socket).exists());
        // A stale socket (its server died without cleaning up) is replaced.
        let stale = std::os::unix::net::UnixListener::bind(&config.socket).unwrap();
        drop(stale);
        assert!(config.socket.exists());
        let again = bind_path(&config).unwrap();
        drop(again);
        // A regular file in the way is never replaced.
        std::fs::write(&config.socket, b"not a socket").unwrap();
        assert!(matches!(bind_path(&config), Err(ListenError::NotASocket { .. })));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[tokio::test]
    async fn a_live_server_without_the_lock_is_not_stolen() {
        let dir = std::env::temp_dir().join(format!("locd-listener-live-{}", std::process::id()));
        let config = config_in(&dir);
        std::fs::create_dir_all(config.socket.parent().unwrap()).unwrap();
        let live = std::os::unix::net::UnixListener::bind(&config.socket).unwrap();
        assert!(matches!(bind_path(&config), Err(ListenError::InUse { .. })));
        drop(live);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
