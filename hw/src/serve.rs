//! Serving a virtual UTM-30LX over a pty or TCP, one client at a time (a real sensor has one
//! host). When a client leaves, the device stops streaming and waits for the next.

use crate::pty::PtyDevice;
use crate::virtual_utm::{ServeEnd, VirtualUtm};
use odoless_robot::{DeviceError, Laser};
use std::io;
use std::net::TcpListener;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// Why serving stopped for good.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// The transport failed (not a client leaving).
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The cause.
        #[source]
        source: io::Error,
    },
    /// The scan source failed.
    #[error("scan source: {0}")]
    Source(#[from] DeviceError),
}

/// Serves clients on the pty until `stop` is set or the source ends; `on_client` is told each
/// time a client arrives and leaves (for the log).
pub fn serve_pty<L: Laser>(
    device: &mut VirtualUtm<L>,
    pty: &mut PtyDevice,
    stop: &AtomicBool,
    mut on_client: impl FnMut(bool),
) -> Result<ServeEnd, ServeError> {
    loop {
        let initial = pty.wait_for_client(stop).map_err(|source| ServeError::Io {
            what: format!("pty {}", pty.path().display()),
            source,
        })?;
        let Some(initial) = initial else {
            return Ok(ServeEnd::Stopped);
        };
        on_client(true);
        let end = device.serve(pty.master(), &initial, stop);
        device.disconnect();
        on_client(false);
        match end? {
            ServeEnd::ClientGone => continue,
            other => return Ok(other),
        }
    }
}

/// Serves TCP clients accepted on `listener` until `stop` is set or the source ends.
pub fn serve_tcp<L: Laser>(
    device: &mut VirtualUtm<L>,
    listener: &TcpListener,
    stop: &AtomicBool,
    mut on_client: impl FnMut(Option<std::net::SocketAddr>),
) -> Result<ServeEnd, ServeError> {
    let io_err = |what: &str| {
        let what = what.to_string();
        move |source| ServeError::Io { what, source }
    };
    listener.set_nonblocking(true).map_err(io_err("listener"))?;
    loop {
        if stop.load(Ordering::Relaxed) {
            return Ok(ServeEnd::Stopped);
        }
        let (mut stream, peer) = match listener.accept() {
            Ok(c) => c,
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(20));
                continue;
            }
            Err(e) => return Err(io_err("accept")(e)),
        };
        stream.set_nonblocking(false).map_err(io_err("client"))?;
        stream.set_nodelay(true).map_err(io_err("client"))?;
        stream
            .set_write_timeout(Some(Duration::from_secs(2)))
            .map_err(io_err("client"))?;
        on_client(Some(peer));
        let end = device.serve(&mut stream, &[], stop);
        device.disconnect();
        on_client(None);
        match end? {
            ServeEnd::ClientGone => continue,
            other => return Ok(other),
        }
    }
}
