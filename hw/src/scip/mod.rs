//! A pure SCIP 2.0 codec (no I/O): command lines, replies, encodings, status codes, the sensor
//! clock. Protocol reference: `shared/docs/scip2.md` (section numbers cited throughout).

mod clock;
mod command;
mod encoding;
mod reply;
mod status;

pub use clock::{ClockSync, SensorClock, TmSample};
pub use command::{Command, Request, ScanKind, ScanRange};
pub use encoding::{
    Encoding, append_data_block, checksum, decode_value, decode_values, encode_value, is_digit,
};
pub use reply::{Framer, MAX_REPLY_BYTES, Reply, ReplyBuilder, ScanData, laser_spec};
pub use status::Status;

/// Why bytes from a sensor are not a valid reply. Every variant is a corrupt or unexpected
/// frame; none is a panic.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ScipError {
    /// The frame does not have the shape the protocol requires.
    #[error("malformed reply: {0}")]
    Malformed(String),
    /// A line's checksum character does not match its contents (scip2.md §2.3).
    #[error("checksum mismatch on {line:?}: sent {sent:?}, computed {computed:?}")]
    Checksum {
        /// The covered text.
        line: String,
        /// The checksum character received.
        sent: char,
        /// The checksum of the text.
        computed: char,
    },
    /// More than [`MAX_REPLY_BYTES`] without a reply end.
    #[error("{0} bytes without a reply end (is the link in raw mode?)")]
    Oversized(usize),
}
