//! The crate's typed errors.

/// What can go wrong when configuring the SLAM. Bad sensor data is not an error: it yields an
/// estimate flagged uncertain.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SlamError {
    /// A parameter is out of its allowed range; the message names the field.
    #[error("slam.{field}: {reason}")]
    InvalidParam {
        /// The offending field of [`crate::SlamParams`].
        field: &'static str,
        /// Why it was rejected.
        reason: String,
    },
    /// Scans and poses given in pairs do not pair up.
    #[error("{scans} scans but {poses} poses: each scan needs exactly one pose")]
    ScansWithoutPoses {
        /// How many scans.
        scans: usize,
        /// How many poses.
        poses: usize,
    },
}
