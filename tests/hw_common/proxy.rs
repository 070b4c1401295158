//! A fault-injecting link between a laser client and a virtual UTM-30LX: clients connect to it
//! over TCP or open its pty, it forwards every byte to the device's TCP port and back, and on
//! request it
//!
//! * **stalls**: holds everything the device sends for a while, then delivers it all (no byte
//!   lost), as a congested USB hub or a busy host does;
//! * **corrupts** one byte of what the device sends, right after a given pattern (e.g. the
//!   first timestamp character of the `TM1` reply), flipping its lowest bit: a checksum error
//!   that leaves the framing intact;
//! * **unplugs** the client's side for a while: the TCP listener or the pty disappears (the
//!   connection closes, the pty's symlink is removed), then comes back at the same address.
//!
//! Each client gets a fresh connection to the device, so the device sees a client leave when
//! the proxy's client leaves or is unplugged.

use std::io::{self, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

use odoless_hw::{PtyDevice, Transport};

/// What the test asks for; read by the proxy thread.
#[derive(Default)]
struct Control {
    stop: AtomicBool,
    hold_until: Mutex<Option<Instant>>,
    unplug_until: Mutex<Option<Instant>>,
    corrupt: Mutex<Option<(Vec<u8>, usize)>>,
    corrupted: AtomicU64,
    unplugs: AtomicU64,
    clients: AtomicU64,
}

fn get<T: Clone>(m: &Mutex<T>) -> T {
    m.lock().unwrap_or_else(|p| p.into_inner()).clone()
}

fn set<T>(m: &Mutex<T>, v: T) {
    *m.lock().unwrap_or_else(|p| p.into_inner()) = v;
}

/// Where clients reach the proxy.
enum Front {
    Tcp {
        addr: String,
        listener: Option<TcpListener>,
    },
    Pty {
        path: PathBuf,
        device: Option<PtyDevice>,
    },
}

/// The proxy, running in its own thread until dropped.
pub struct FaultProxy {
    /// What a client is given: `tcp://127.0.0.1:PORT` or the pty's path.
    pub at: String,
    ctl: Arc<Control>,
    handle: Option<JoinHandle<()>>,
}

impl FaultProxy {
    /// Clients connect over TCP (a free loopback port); `upstream` is the device's `HOST:PORT`.
    pub fn tcp(upstream: &str) -> Self {
        let listener = TcpListener::bind("127.0.0.1:0").expect("bind the proxy");
        let addr = listener.local_addr().unwrap().to_string();
        Self::start(
            format!("tcp://{addr}"),
            upstream,
            Front::Tcp {
                addr,
                listener: Some(listener),
            },
        )
    }

    /// Clients open a pty symlinked at `path`; `upstream` is the device's `HOST:PORT`.
    pub fn pty(upstream: &str, path: &Path) -> Self {
        let device = create_pty(path).expect("create the proxy's pty");
        Self::start(
            path.display().to_string(),
            upstream,
            Front::Pty {
                path: path.to_path_buf(),
                device: Some(device),
            },
        )
    }

    fn start(at: String, upstream: &str, front: Front) -> Self {
        let ctl = Arc::new(Control::default());
        let c = ctl.clone();
        let upstream = upstream.to_string();
        let handle = thread::spawn(move || run(front, &upstream, &c));
        Self {
            at,
            ctl,
            handle: Some(handle),
        }
    }

    /// Holds the device's output for `d` from now, then delivers it.
    pub fn stall(&self, d: Duration) {
        set(&self.ctl.hold_until, Some(Instant::now() + d));
    }

    /// Corrupts, once, the byte `offset` bytes after the next occurrence of `pattern` in the
    /// device's output (a LF there is skipped for the next byte, so frames stay frames).
    pub fn corrupt_after(&self, pattern: &[u8], offset: usize) {
        set(&self.ctl.corrupt, Some((pattern.to_vec(), offset)));
    }

    /// Cuts the client off and makes the proxy unreachable for `d` from now.
    pub fn unplug(&self, d: Duration) {
        set(&self.ctl.unplug_until, Some(Instant::now() + d));
    }

    /// Bytes corrupted so far.
    pub fn corrupted(&self) -> u64 {
        self.ctl.corrupted.load(Ordering::SeqCst)
    }

    /// Unplugs done so far.
    pub fn unplugs(&self) -> u64 {
        self.ctl.unplugs.load(Ordering::SeqCst)
    }

    /// Clients served so far.
    pub fn clients(&self) -> u64 {
        self.ctl.clients.load(Ordering::SeqCst)
    }
}

impl Drop for FaultProxy {
    fn drop(&mut self) {
        self.ctl.stop.store(true, Ordering::SeqCst);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// One client's session: its link and the device connection made for it.
struct Session {
    client: Box<dyn Transport + Send>,
    device: TcpStream,
    /// Device output not yet delivered (held by a stall, or not yet accepted by the client).
    pending: Vec<u8>,
}

/// Scans the device's output for the corruption pattern.
#[derive(Default)]
struct Corrupter {
    window: Vec<u8>,
    countdown: Option<usize>,
}

impl Corrupter {
    fn apply(&mut self, bytes: &mut [u8], ctl: &Control) {
        for b in bytes.iter_mut() {
            let rule = get(&ctl.corrupt);
            let Some((pattern, offset)) = rule else {
                self.window.clear();
                self.countdown = None;
                continue;
            };
            match self.countdown {
                Some(0) if *b != b'\n' => {
                    *b ^= 0x01;
                    self.countdown = None;
                    set(&ctl.corrupt, None);
                    ctl.corrupted.fetch_add(1, Ordering::SeqCst);
                    continue;
                }
                Some(0) => {}
                Some(k) => self.countdown = Some(k - 1),
                None => {}
            }
            self.window.push(*b);
            if self.window.len() > pattern.len() {
                self.window.remove(0);
            }
            if self.countdown.is_none() && self.window == pattern {
                self.countdown = Some(offset);
            }
        }
    }
}

fn connect_device(upstream: &str) -> io::Result<TcpStream> {
    let s = TcpStream::connect(upstream)?;
    s.set_nodelay(true)?;
    s.set_read_timeout(Some(Duration::from_millis(2)))?;
    Ok(s)
}

fn is_quiet(e: &io::Error) -> bool {
    odoless_hw::transport::is_timeout(e)
}

fn run(mut front: Front, upstream: &str, ctl: &Control) {
    let mut session: Option<Session> = None;
    let mut corrupter = Corrupter::default();
    let mut buf = vec![0u8; 16 * 1024];
    while !ctl.stop.load(Ordering::SeqCst) {
        let now = Instant::now();
        // Unplugged: no session, no way in, until the time is up.
        if let Some(until) = get(&ctl.unplug_until) {
            if now < until {
                if session.take().is_some() || front_is_up(&front) {
                    ctl.unplugs.fetch_add(1, Ordering::SeqCst);
                }
                take_down(&mut front);
                thread::sleep(Duration::from_millis(10));
                continue;
            }
            set(&ctl.unplug_until, None);
            bring_up(&mut front);
        }
        // A new client?
        if session.is_none() {
            match accept(&mut front) {
                Some((client, initial)) => match connect_device(upstream) {
                    Ok(mut device) => {
                        ctl.clients.fetch_add(1, Ordering::SeqCst);
                        if !initial.is_empty() && device.write_all(&initial).is_err() {
                            continue;
                        }
                        corrupter = Corrupter::default();
                        session = Some(Session {
                            client,
                            device,
                            pending: Vec::new(),
                        });
                    }
                    Err(_) => {
                        thread::sleep(Duration::from_millis(20));
                        continue;
                    }
                },
                None => {
                    thread::sleep(Duration::from_millis(5));
                    continue;
                }
            }
        }
        let Some(s) = session.as_mut() else { continue };
        if !pump(s, ctl, &mut corrupter, &mut buf) {
            // Either side left: the other side's session ends too.
            session = None;
        }
    }
}

/// Moves bytes both ways once; false when the session is over.
fn pump(s: &mut Session, ctl: &Control, corrupter: &mut Corrupter, buf: &mut [u8]) -> bool {
    // Client → device, never held.
    let _ = s.client.set_timeout(Duration::from_millis(2));
    match s.client.read(buf) {
        Ok(0) => return false,
        Ok(n) => {
            if s.device.write_all(&buf[..n]).is_err() {
                return false;
            }
        }
        Err(e) if is_quiet(&e) => {}
        Err(_) => return false,
    }
    // Device → proxy buffer.
    match s.device.read(buf) {
        Ok(0) => return false,
        Ok(n) => {
            let chunk = &mut buf[..n];
            corrupter.apply(chunk, ctl);
            s.pending.extend_from_slice(chunk);
        }
        Err(e) if is_quiet(&e) => {}
        Err(_) => return false,
    }
    // Proxy buffer → client, unless held.
    let held = get(&ctl.hold_until).is_some_and(|t| Instant::now() < t);
    if !held && !s.pending.is_empty() {
        let _ = s.client.set_timeout(Duration::from_millis(5));
        let n = s.pending.len().min(4096);
        match s.client.write(&s.pending[..n]) {
            Ok(0) => return false,
            Ok(n) => {
                s.pending.drain(..n);
                let _ = s.client.flush();
            }
            Err(e) if is_quiet(&e) => {}
            Err(_) => return false,
        }
    }
    true
}

fn front_is_up(front: &Front) -> bool {
    match front {
        Front::Tcp { listener, .. } => listener.is_some(),
        Front::Pty { device, .. } => device.is_some(),
    }
}

fn take_down(front: &mut Front) {
    match front {
        Front::Tcp { listener, .. } => *listener = None,
        Front::Pty { device, .. } => *device = None,
    }
}

fn bring_up(front: &mut Front) {
    match front {
        Front::Tcp { addr, listener } => {
            // The same port again (std sets SO_REUSEADDR); retried by the main loop if busy.
            *listener = TcpListener::bind(addr.as_str()).ok();
        }
        Front::Pty { path, device } => *device = create_pty(path),
    }
}

/// A pty whose master never blocks a write: a write to a pty master that does not fit waits
/// for the client to read, and no longer returns when the client has gone, so a proxy holding
/// a stall's worth of output would hang in it. Non-blocking, a full pty is "try again later".
fn create_pty(path: &Path) -> Option<PtyDevice> {
    use nix::fcntl::{FcntlArg, OFlag, fcntl};
    use std::os::fd::AsRawFd;
    let mut d = PtyDevice::create(Some(path)).ok()?;
    fcntl(d.master().as_raw_fd(), FcntlArg::F_SETFL(OFlag::O_NONBLOCK)).ok()?;
    Some(d)
}

/// A client that has arrived, and the bytes it sent on arrival.
fn accept(front: &mut Front) -> Option<(Box<dyn Transport + Send>, Vec<u8>)> {
    if !front_is_up(front) {
        bring_up(front);
    }
    match front {
        Front::Tcp { listener, .. } => {
            let l = listener.as_ref()?;
            l.set_nonblocking(true).ok()?;
            let (stream, _) = l.accept().ok()?;
            stream.set_nonblocking(false).ok()?;
            stream.set_nodelay(true).ok()?;
            Some((Box::new(stream), Vec::new()))
        }
        Front::Pty { device, .. } => {
            let d = device.as_mut()?;
            let master = d.master();
            Transport::set_timeout(master, Duration::from_millis(5)).ok()?;
            let mut b = [0u8; 256];
            let initial = match master.read(&mut b) {
                Ok(n) => b[..n].to_vec(),
                Err(e) if e.kind() == io::ErrorKind::TimedOut => Vec::new(),
                // No client holds the pty open.
                Err(_) => return None,
            };
            // (Output an earlier client left unread may still be queued: the driver drops stale
            // input when it opens the port.)
            let link = master.try_clone_native().ok()?;
            Some((Box::new(link), initial))
        }
    }
}
