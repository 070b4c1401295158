//! The byte links the drivers and the virtual devices run over: USB serial (`/dev/ttyACM0`,
//! through `serialport`), TCP (the Ethernet Hokuyo models, port 10940) and pseudo-terminals.
//!
//! Drivers are generic over [`Transport`] — `Read + Write` plus a read timeout — so the same
//! protocol code runs over a real device, a pty, a socket or an in-memory script in tests.

use serialport::{ClearBuffer, SerialPort, TTYPort};
use std::io::{self, Read, Write};
use std::net::TcpStream;
use std::path::PathBuf;
use std::time::Duration;

/// A byte link with a settable read timeout. `read` must return (with data, or an error of kind
/// `TimedOut`/`WouldBlock`) within the timeout, so that every wait in a driver is bounded.
pub trait Transport: Read + Write {
    /// Bounds the next reads (on serial ports, writes too).
    fn set_timeout(&mut self, timeout: Duration) -> io::Result<()>;
    /// Drops bytes received but not yet read: stale output of an earlier session. `serialport`
    /// does not flush on open on Linux (scip2.md, pty pitfalls).
    fn discard_input(&mut self) -> io::Result<()> {
        Ok(())
    }
}

impl Transport for TcpStream {
    fn set_timeout(&mut self, timeout: Duration) -> io::Result<()> {
        self.set_read_timeout(Some(timeout.max(Duration::from_millis(1))))
    }
}

impl Transport for TTYPort {
    fn set_timeout(&mut self, timeout: Duration) -> io::Result<()> {
        SerialPort::set_timeout(self, timeout).map_err(io::Error::from)
    }
    fn discard_input(&mut self) -> io::Result<()> {
        self.clear(ClearBuffer::Input).map_err(io::Error::from)
    }
}

impl Transport for Box<dyn SerialPort> {
    fn set_timeout(&mut self, timeout: Duration) -> io::Result<()> {
        SerialPort::set_timeout(self.as_mut(), timeout).map_err(io::Error::from)
    }
    fn discard_input(&mut self) -> io::Result<()> {
        self.clear(ClearBuffer::Input).map_err(io::Error::from)
    }
}

impl<T: Transport + ?Sized> Transport for Box<T> {
    fn set_timeout(&mut self, timeout: Duration) -> io::Result<()> {
        (**self).set_timeout(timeout)
    }
    fn discard_input(&mut self) -> io::Result<()> {
        (**self).discard_input()
    }
}

/// Whether an I/O error only means "nothing arrived in time".
pub fn is_timeout(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted
    )
}

/// Something that can (re)open a link: what lets a driver come back after an unplug.
pub trait Connect {
    /// The link type.
    type Link: Transport;
    /// Opens a fresh link.
    fn connect(&mut self) -> io::Result<Self::Link>;
    /// A name for messages (`/dev/ttyACM0`, `tcp://127.0.0.1:10940`).
    fn name(&self) -> String;
}

/// Where a device is: a serial device path or a TCP address.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Endpoint {
    /// A serial device, e.g. `/dev/ttyACM0` (or a pty path).
    Serial(PathBuf),
    /// A TCP `host:port`.
    Tcp(String),
}

impl Endpoint {
    /// `tcp://HOST:PORT` is TCP; anything else is a serial device path.
    pub fn parse(s: &str) -> Endpoint {
        match s.strip_prefix("tcp://") {
            Some(addr) => Endpoint::Tcp(addr.to_string()),
            None => Endpoint::Serial(PathBuf::from(s)),
        }
    }
}

impl std::fmt::Display for Endpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Endpoint::Serial(p) => write!(f, "{}", p.display()),
            Endpoint::Tcp(a) => write!(f, "tcp://{a}"),
        }
    }
}

/// Opens a serial device (or pty) in raw 8N1 at `baud`, exclusively, with stale input and
/// output flushed.
pub fn open_serial(path: &std::path::Path, baud: u32) -> io::Result<TTYPort> {
    let name = path.to_string_lossy();
    let port = serialport::new(name.as_ref(), baud)
        .timeout(Duration::from_millis(100))
        .open_native()
        .map_err(|e| io::Error::other(format!("{}: {e}", path.display())))?;
    port.clear(ClearBuffer::All).map_err(io::Error::from)?;
    Ok(port)
}

/// A boxed link of either kind.
pub type AnyLink = Box<dyn Transport + Send>;

/// How long a TCP connect may take.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(3);

impl Connect for Endpoint {
    type Link = AnyLink;

    fn connect(&mut self) -> io::Result<AnyLink> {
        match self {
            // The bit rate is meaningless over USB CDC-ACM (scip2.md §1); 115200 suits
            // USB-serial adapters too.
            Endpoint::Serial(path) => Ok(Box::new(open_serial(path, 115_200)?)),
            Endpoint::Tcp(addr) => {
                use std::net::ToSocketAddrs;
                let mut last = io::Error::new(io::ErrorKind::NotFound, "no address");
                for a in addr.to_socket_addrs()? {
                    match TcpStream::connect_timeout(&a, CONNECT_TIMEOUT) {
                        Ok(s) => {
                            s.set_nodelay(true)?;
                            s.set_write_timeout(Some(Duration::from_secs(2)))?;
                            return Ok(Box::new(s));
                        }
                        Err(e) => last = e,
                    }
                }
                Err(last)
            }
        }
    }

    fn name(&self) -> String {
        self.to_string()
    }
}

/// A connector from a closure (tests, or links this module does not know).
pub struct ConnectFn<F> {
    name: String,
    f: F,
}

impl<F> ConnectFn<F> {
    /// Names a closure that opens links.
    pub fn new(name: impl Into<String>, f: F) -> Self {
        Self {
            name: name.into(),
            f,
        }
    }
}

impl<T: Transport, F: FnMut() -> io::Result<T>> Connect for ConnectFn<F> {
    type Link = T;
    fn connect(&mut self) -> io::Result<T> {
        (self.f)()
    }
    fn name(&self) -> String {
        self.name.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints() {
        assert_eq!(
            Endpoint::parse("tcp://127.0.0.1:10940"),
            Endpoint::Tcp("127.0.0.1:10940".into())
        );
        assert_eq!(
            Endpoint::parse("/dev/ttyACM0"),
            Endpoint::Serial("/dev/ttyACM0".into())
        );
        assert_eq!(Endpoint::parse("/dev/ttyACM0").to_string(), "/dev/ttyACM0");
    }

    #[test]
    fn a_missing_device_is_a_clear_error() {
        let mut e = Endpoint::parse("/nonexistent/ttyACM9");
        let err = e.connect().err().unwrap();
        assert!(!err.to_string().is_empty());
    }
}
