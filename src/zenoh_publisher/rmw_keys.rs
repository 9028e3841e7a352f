//! How rmw_zenoh (ROS 2's Zenoh middleware, Jazzy and later) names things on Zenoh, from its design document
//! (ros2/rmw_zenoh, docs/design.md: "Topic and Service name mapping to Zenoh key expressions", "Graph Cache",
//! "Publishers"):
//! - a topic's data: `<domain_id>/<fully qualified name without the leading />/<DDS type name>/<type hash>`;
//! - the liveliness token that makes an entity part of the ROS graph (`ros2 node list`, `ros2 topic list`, matching):
//!   `@ros2_lv/<domain_id>/<session id>/<node id>/<entity id>/<kind>/<enclave>/<namespace>/<node>` for a node (kind
//!   `NN`), followed by `/<topic>/<DDS type name>/<type hash>/<qos>` for a publisher (kind `MP`); names "mangled"
//!   (each `/` replaced by `%`), an empty enclave or namespace written `%`;
//! - each sample's attachment: the sequence number (i64 LE), the source timestamp (ns since the Unix epoch, i64 LE),
//!   the GID's length (one byte, 16) and the publisher's 16-byte GID.

/// A ROS 2 message type as rmw_zenoh keys it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RosType {
    /// `package/msg/Name`
    pub name: &'static str,
    /// The type's RIHS01 hash (REP-2016): SHA-256 of its type description, as `rosidl` generates it.
    pub hash: &'static str,
}

impl RosType {
    /// The name as DDS declares it and rmw_zenoh keys it: `package::msg::dds_::Name_`.
    pub fn dds_name(&self) -> String {
        let mut parts = self.name.split('/');
        let (package, kind, name) = (parts.next(), parts.next(), parts.next());
        match (package, kind, name) {
            (Some(package), Some(kind), Some(name)) => format!("{package}::{kind}::dds_::{name}_"),
            _ => self.name.replace('/', "::"),
        }
    }
}

// The RIHS01 hashes of ROS 2 Jazzy's interfaces (rosidl_generator_type_description's output for the released
// packages; the same values are published by every rmw_zenoh-compatible client library, and the HIL test
// `zenoh_ros` recomputes each one from the type descriptions of the `rosbags` package's Jazzy type store).
pub const ODOMETRY: RosType = RosType {
    name: "nav_msgs/msg/Odometry",
    hash: "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
};
pub const NAV_SAT_FIX: RosType = RosType {
    name: "sensor_msgs/msg/NavSatFix",
    hash: "RIHS01_62223ab3fe210a15976021da7afddc9e200dc9ec75231c1b6a557fc598a65404",
};
pub const POSE_WITH_COVARIANCE_STAMPED: RosType = RosType {
    name: "geometry_msgs/msg/PoseWithCovarianceStamped",
    hash: "RIHS01_26432f9803e43727d3c8f668d1fdb3c630f548af631e2f4e31382371bfea3b6e",
};
pub const TF_MESSAGE: RosType = RosType {
    name: "tf2_msgs/msg/TFMessage",
    hash: "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
};
pub const DIAGNOSTIC_ARRAY: RosType = RosType {
    name: "diagnostic_msgs/msg/DiagnosticArray",
    hash: "RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e",
};

/// The ROS node every topic belongs to.
pub const NODE_NAME: &str = "locd";

/// `/` as `%`: how rmw_zenoh writes a ROS name inside one key chunk.
pub fn mangle(name: &str) -> String {
    if name.is_empty() {
        "%".into()
    } else {
        name.replace('/', "%")
    }
}

/// Where one daemon's ROS entities live: its domain, its session and its namespace.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RosGraph {
    pub domain_id: u32,
    /// The Zenoh session id, as Zenoh prints it.
    pub session_id: String,
    /// One ROS name token (`robot1`): the namespace is `/robot1`.
    pub namespace: String,
}

/// rmw_zenoh's defaults, which its QoS string leaves out (an empty field means "the default").
const DEFAULT_DEPTH: u32 = 42;

/// The QoS locd's publishers declare: reliable, volatile, keep last `depth`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PublisherQos {
    pub depth: u32,
}

impl PublisherQos {
    /// rmw_zenoh's compact form: `reliability:durability:history,depth:deadline s,ns:lifespan s,ns:liveliness,lease
    /// s,ns`, each field empty where it has rmw_zenoh's default (reliable, volatile, keep last 42, infinite
    /// durations, automatic liveliness).
    pub fn key_chunk(&self) -> String {
        let depth = if self.depth == DEFAULT_DEPTH {
            String::new()
        } else {
            self.depth.to_string()
        };
        format!("::,{depth}:,:,:,,")
    }
}

impl RosGraph {
    /// `/robot1/odom`
    pub fn topic_name(&self, topic: &str) -> String {
        format!("/{}/{topic}", self.namespace)
    }

    /// The key a topic's samples are put on.
    pub fn topic_key(&self, topic: &str, ty: &RosType) -> String {
        format!(
            "{}/{}/{topic}/{}/{}",
            self.domain_id,
            self.namespace,
            ty.dds_name(),
            ty.hash
        )
    }

    fn token_prefix(&self, entity_id: u32, kind: &str) -> String {
        format!(
            "@ros2_lv/{}/{}/0/{entity_id}/{kind}/%/{}/{NODE_NAME}",
            self.domain_id,
            self.session_id,
            mangle(&format!("/{}", self.namespace)),
        )
    }

    /// The node's liveliness token (node id 0, entity id 0).
    pub fn node_token(&self) -> String {
        self.token_prefix(0, "NN")
    }

    /// A publisher's liveliness token; `entity_id` is unique within the node and not 0.
    pub fn publisher_token(&self, entity_id: u32, topic: &str, ty: &RosType, qos: PublisherQos) -> String {
        format!(
            "{}/{}/{}/{}/{}",
            self.token_prefix(entity_id, "MP"),
            mangle(&self.topic_name(topic)),
            ty.dds_name(),
            ty.hash,
            qos.key_chunk()
        )
    }
}

/// A publisher's GID: unique per publisher and session. (rmw_zenoh derives its own from a hash of the token; a
/// subscriber only compares GIDs with each other.)
pub fn publisher_gid(session_id: &[u8; 16], entity_id: u32) -> [u8; 16] {
    let mut gid = *session_id;
    for (g, e) in gid[12..].iter_mut().zip(entity_id.to_le_bytes()) {
        *g ^= e;
    }
    gid
}

/// A sample's attachment: sequence number, source time (ns since the Unix epoch) and the publisher's GID.
pub fn attachment(sequence: i64, source_time_ns: i64, gid: &[u8; 16]) -> [u8; 33] {
    let mut out = [0u8; 33];
    out[..8].copy_from_slice(&sequence.to_le_bytes());
    out[8..16].copy_from_slice(&source_time_ns.to_le_bytes());
    out[16] = 16;
    out[17..].copy_from_slice(gid);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn graph() -> RosGraph {
        RosGraph {
            domain_id: 2,
            session_id: "8b20917502ee955ac4476e0266340d5c".into(),
            namespace: "robot1".into(),
        }
    }

    #[test]
    fn keys_are_laid_out_as_rmw_zenohs_design_shows_them() {
        let g = graph();
        assert_eq!(
            g.topic_key("odom", &ODOMETRY),
            "2/robot1/odom/nav_msgs::msg::dds_::Odometry_/\
             RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0"
        );
        assert_eq!(
            g.node_token(),
            "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/0/NN/%/%robot1/locd"
        );
        // The design document's talker publishes with depth 7 and writes `::,7:,:,:,,`; depth 10 as ROS's default
        // profile.
        assert_eq!(PublisherQos { depth: 7 }.key_chunk(), "::,7:,:,:,,");
        assert_eq!(PublisherQos { depth: 42 }.key_chunk(), "::,:,:,:,,");
        assert_eq!(
            g.publisher_token(3, "tf", &TF_MESSAGE, PublisherQos { depth: 10 }),
            "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/3/MP/%/%robot1/locd/%robot1%tf/\
             tf2_msgs::msg::dds_::TFMessage_/RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087/\
             ::,10:,:,:,,"
        );
        assert_eq!(
            DIAGNOSTIC_ARRAY.dds_name(),
            "diagnostic_msgs::msg::dds_::DiagnosticArray_"
        );
        assert_eq!(mangle(""), "%");
    }

    #[test]
    fn the_attachment_is_sequence_time_and_gid() {
        let session = [7u8; 16];
        let (a, b) = (publisher_gid(&session, 1), publisher_gid(&session, 2));
        assert_ne!(a, b);
        let bytes = attachment(5, 1_700_000_000_123_456_789, &a);
        assert_eq!(i64::from_le_bytes(bytes[..8].try_into().unwrap()), 5);
        assert_eq!(
            i64::from_le_bytes(bytes[8..16].try_into().unwrap()),
            1_700_000_000_123_456_789
        );
        assert_eq!((bytes[16], &bytes[17..]), (16, &a[..]));
    }
}
