//! Pseudo-terminals for the virtual devices, with the pitfalls of scip2.md ("Pitfalls of a
//! pseudo-terminal device") handled:
//!
//! * raw mode: `serialport`'s `TTYPort::pair()` puts the pair in raw mode at creation, so the
//!   line discipline neither echoes the device's replies back nor turns LF into CR LF;
//! * the device keeps only the master: with no client holding the slave open, reads on the
//!   master fail at once (POLLHUP), which is how a client's leaving is noticed;
//! * stale output: when a client arrives, output still queued from the previous one is flushed.
//!
//! No `unsafe` is needed: `serialport` owns the `openpt`/`grantpt`/`unlockpt` calls.

use serialport::{ClearBuffer, SerialPort, TTYPort};
use std::io::{self, Read};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// The master side of a pty, its slave reachable through a symlink.
pub struct PtyDevice {
    master: TTYPort,
    slave: PathBuf,
    link: Option<PathBuf>,
}

impl PtyDevice {
    /// Creates a pty pair; with `link`, a symlink at that path points to the slave (an existing
    /// symlink there is replaced; any other file is an error).
    pub fn create(link: Option<&Path>) -> io::Result<Self> {
        let (master, slave) = TTYPort::pair().map_err(io::Error::from)?;
        let slave_path = PathBuf::from(
            slave
                .name()
                .ok_or_else(|| io::Error::other("the pty slave has no name"))?,
        );
        // Closing our slave handle lets the master see when no client holds it (POLLHUP).
        drop(slave);
        if let Some(l) = link {
            if let Ok(m) = std::fs::symlink_metadata(l) {
                if !m.file_type().is_symlink() {
                    return Err(io::Error::new(
                        io::ErrorKind::AlreadyExists,
                        format!("{} exists and is not a symlink", l.display()),
                    ));
                }
                std::fs::remove_file(l)?;
            }
            std::os::unix::fs::symlink(&slave_path, l)?;
        }
        Ok(Self {
            master,
            slave: slave_path,
            link: link.map(Path::to_path_buf),
        })
    }

    /// The path clients open: the symlink if there is one, else the slave device.
    pub fn path(&self) -> &Path {
        self.link.as_deref().unwrap_or(&self.slave)
    }

    /// The slave device (`/dev/pts/N`).
    pub fn slave_path(&self) -> &Path {
        &self.slave
    }

    /// The master side.
    pub fn master(&mut self) -> &mut TTYPort {
        &mut self.master
    }

    /// Waits until a client holds the slave open (or `stop` is set: then `Ok(None)`), and
    /// returns the bytes it has sent so far. Stale output is flushed on arrival.
    pub fn wait_for_client(&mut self, stop: &AtomicBool) -> io::Result<Option<Vec<u8>>> {
        let mut buf = [0u8; 256];
        loop {
            if stop.load(Ordering::Relaxed) {
                return Ok(None);
            }
            SerialPort::set_timeout(&mut self.master, Duration::from_millis(20))
                .map_err(io::Error::from)?;
            match self.master.read(&mut buf) {
                Ok(n) => {
                    let _ = self.master.clear(ClearBuffer::Output);
                    return Ok(Some(buf[..n].to_vec()));
                }
                Err(e) if e.kind() == io::ErrorKind::TimedOut => {
                    let _ = self.master.clear(ClearBuffer::Output);
                    return Ok(Some(Vec::new()));
                }
                // No client: POLLHUP (BrokenPipe) or EIO; poll again shortly.
                Err(_) => std::thread::sleep(Duration::from_millis(20)),
            }
        }
    }
}

impl Drop for PtyDevice {
    fn drop(&mut self) {
        if let Some(l) = &self.link
            && std::fs::read_link(l).is_ok_and(|t| t == self.slave)
        {
            let _ = std::fs::remove_file(l);
        }
    }
}
