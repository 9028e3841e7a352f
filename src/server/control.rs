//! Who may move the robot: motion requests (`GOTO`, `ROUTE`, `STOP`) are accepted only on the Unix socket and only
//! from a peer whose uid, or one of whose groups, `[control]` allows. The peer is read from the socket itself
//! (SO_PEERCRED: uid, gid and pid at connect time), its supplementary groups from `/proc/<pid>/status`, so a client
//! cannot claim to be someone else. TCP clients have no credentials and are never authorised.

use super::listener::{resolve_group, ListenError};
use crate::validation::{Checker, Validate};
use serde::{Deserialize, Serialize};

/// The `[control]` section. Absent or empty: nobody may move the robot.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlConfig {
    /// Users (numeric uids) allowed to send motion requests.
    pub allowed_uids: Vec<u32>,
    /// Groups (names from /etc/group, or numeric gids) whose members may send motion requests.
    pub allowed_groups: Vec<String>,
}

impl Validate for ControlConfig {
    fn validate(&self, check: &mut Checker) {
        for group in &self.allowed_groups {
            check.require("allowed_groups", !group.trim().is_empty(), || {
                "an empty group name".to_string()
            });
        }
    }
}

/// A Unix-socket client's credentials.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Peer {
    pub uid: u32,
    pub pid: Option<i32>,
    /// The primary gid and the supplementary groups.
    pub groups: Vec<u32>,
}

impl Peer {
    /// The credentials of the process at the other end of `stream`.
    pub fn of(stream: &tokio::net::UnixStream) -> std::io::Result<Peer> {
        let cred = stream.peer_cred()?;
        let pid = cred.pid();
        let mut groups = vec![cred.gid()];
        if let Some(pid) = pid {
            groups.extend(supplementary_groups(pid).into_iter().filter(|g| *g != cred.gid()));
        }
        Ok(Peer {
            uid: cred.uid(),
            pid,
            groups,
        })
    }
}

/// The `Groups:` line of `/proc/<pid>/status`; none when the process is gone or the file unreadable.
fn supplementary_groups(pid: i32) -> Vec<u32> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    groups_in_status(&status)
}

fn groups_in_status(status: &str) -> Vec<u32> {
    status
        .lines()
        .find_map(|l| l.strip_prefix("Groups:"))
        .map(|g| g.split_whitespace().filter_map(|n| n.parse().ok()).collect())
        .unwrap_or_default()
}

/// `[control]` with its groups resolved to gids (at start-up, so a typo fails the daemon rather than a client).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Authoriser {
    uids: Vec<u32>,
    gids: Vec<u32>,
}

/// Why a motion request was refused.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("not authorised: {0}")]
pub struct NotAuthorised(pub &'static str);

impl Authoriser {
    pub fn new(config: &ControlConfig) -> Result<Self, ListenError> {
        let gids = config
            .allowed_groups
            .iter()
            .map(|g| resolve_group(g.trim()))
            .collect::<Result<_, _>>()?;
        Ok(Authoriser {
            uids: config.allowed_uids.clone(),
            gids,
        })
    }

    /// Whether `peer` (none for a TCP client) may move the robot.
    pub fn check(&self, peer: Option<&Peer>) -> Result<(), NotAuthorised> {
        let Some(peer) = peer else {
            return Err(NotAuthorised("motion requests are accepted only on the Unix socket"));
        };
        if self.uids.contains(&peer.uid) || peer.groups.iter().any(|g| self.gids.contains(g)) {
            Ok(())
        } else {
            Err(NotAuthorised("this user is not allowed by [control]"))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn peer(uid: u32, groups: &[u32]) -> Peer {
        Peer {
            uid,
            pid: Some(42),
            groups: groups.to_vec(),
        }
    }

    #[test]
    fn a_uid_or_a_group_allows_and_tcp_never_does() {
        let auth = Authoriser::new(&ControlConfig {
            allowed_uids: vec![1000],
            allowed_groups: vec!["27".into()],
        })
        .unwrap();
        assert_eq!(auth.check(Some(&peer(1000, &[1000]))), Ok(()));
        assert_eq!(auth.check(Some(&peer(1001, &[1001, 27]))), Ok(()));
        assert!(auth.check(Some(&peer(1001, &[1001, 28]))).is_err());
        let tcp = auth.check(None).unwrap_err();
        assert!(tcp.to_string().starts_with("not authorised"), "{tcp}");
        assert!(
            Authoriser::default().check(Some(&peer(0, &[0]))).is_err(),
            "empty [control]: nobody"
        );
    }

    #[test]
    fn supplementary_groups_are_read_from_proc_status() {
        let status = "Name:\tx\nUid:\t1000\t1000\t1000\t1000\nGroups:\t4 24 27 1000 \nNgid:\t0\n";
        assert_eq!(groups_in_status(status), vec![4, 24, 27, 1000]);
        assert!(groups_in_status("Name:\tx\n").is_empty());
    }

    #[test]
    fn an_unknown_group_name_fails_at_start_up() {
        let err = Authoriser::new(&ControlConfig {
            allowed_uids: Vec::new(),
            allowed_groups: vec!["no-such-group-locd".into()],
        })
        .unwrap_err();
        assert!(err.to_string().contains("no-such-group-locd"), "{err}");
    }

    #[tokio::test]
    async fn the_peer_of_a_socket_pair_is_this_process() {
        let (a, _b) = tokio::net::UnixStream::pair().unwrap();
        let me = Peer::of(&a).unwrap();
        assert_eq!(me.uid, rustix::process::getuid().as_raw());
        assert_eq!(me.pid, Some(std::process::id() as i32));
        assert_eq!(me.groups[0], rustix::process::getgid().as_raw());
    }
}
