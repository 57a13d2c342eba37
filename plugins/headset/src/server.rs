//! The WebXR transport: one TCP port serving the page (HTTP GET) and the link (WebSocket
//! upgrade on the same port), a thread per connection. Plain Rust, no Bevy types.
//!
//! The frame loop never waits on a client: it hands messages to each client's bounded queue
//! ([`QUEUE`] messages) with `try_send`; a client whose queue is full misses that message and
//! is marked for a full refresh, sent when its queue has room again. Each connection's own
//! thread does the writing (and blocks on a slow network only itself).

use crate::protocol::{self, ClientMessage, Refusal};
use crate::transport::Transport;
use std::collections::VecDeque;
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tungstenite::protocol::frame::coding::CloseCode;
use tungstenite::protocol::{CloseFrame, WebSocketConfig};
use tungstenite::{Message, WebSocket};

/// Messages a client's queue holds before it counts as behind.
pub const QUEUE: usize = 32;
/// A connection must say hello within this.
const HELLO_TIMEOUT: Duration = Duration::from_secs(5);
/// How long a connection thread waits for a client's message before looking at its queue
/// again: the most a queued message waits for its thread (5 ms gave a median texel latency
/// of 6.8 ms on loopback, p95 13.5 ms).
const POLL: Duration = Duration::from_millis(1);

/// What the server serves and checks.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    pub listen: SocketAddr,
    /// The pairing token a client's hello must carry.
    pub token: String,
    /// The page (`GET /`).
    pub page: &'static str,
    /// At most this many clients at once.
    pub max_clients: usize,
    /// Serve HTTPS and WSS with this identity (plain HTTP and WS without).
    pub tls: Option<Arc<rustls::ServerConfig>>,
}

pub use crate::transport::{Event, Outgoing};

struct Client {
    id: u32,
    /// Ready-to-write messages (their payloads are shared between clients, not copied).
    tx: SyncSender<Message>,
    /// Missed a message: owes a full refresh.
    behind: Arc<AtomicBool>,
    /// Texel messages handed to this client's queue (its `seq`).
    seq: Arc<AtomicU32>,
    /// Messages in its queue now.
    queued: Arc<AtomicUsize>,
}

#[derive(Default)]
struct Shared {
    clients: Mutex<Vec<Client>>,
    events: Mutex<VecDeque<Event>>,
    stop: AtomicBool,
    next_id: AtomicU32,
    bytes_sent: AtomicU64,
    /// Texel messages handed to all clients (broadcasts, not the per-client refreshes).
    texels_broadcast: AtomicU64,
}

impl Shared {
    fn event(&self, e: Event) {
        if let Ok(mut q) = self.events.lock() {
            // Bounded: a flood of poses from a client is thinned, not hoarded.
            if q.len() > 10_000 {
                q.pop_front();
            }
            q.push_back(e);
        }
    }
}

/// The running server (stopped when dropped).
pub struct Server {
    pub addr: SocketAddr,
    /// Whether it serves HTTPS/WSS.
    pub tls: bool,
    shared: Arc<Shared>,
    accept: Option<std::thread::JoinHandle<()>>,
    /// The primary client's clock on the process's wall clock ([`Transport::map_clock`]).
    clock: Mutex<holospray::domain::clock_sync::ClockSync>,
}

impl Server {
    /// Binds `config.listen` and starts accepting.
    pub fn start(config: ServerConfig) -> std::io::Result<Self> {
        let listener = TcpListener::bind(config.listen)?;
        let addr = listener.local_addr()?;
        let tls = config.tls.is_some();
        listener.set_nonblocking(true)?;
        let shared = Arc::new(Shared::default());
        let s = shared.clone();
        let accept =
            std::thread::Builder::new().name("headset-accept".into()).spawn(move || {
                while !s.stop.load(Ordering::Relaxed) {
                    match listener.accept() {
                        Ok((stream, peer)) => {
                            let (s, config) = (s.clone(), config.clone());
                            let _ = std::thread::Builder::new()
                                .name("headset-conn".into())
                                .spawn(move || connection(stream, peer, &s, &config));
                        }
                        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                            std::thread::sleep(Duration::from_millis(20));
                        }
                        Err(_) => std::thread::sleep(Duration::from_millis(20)),
                    }
                }
            })?;
        let clock = Mutex::new(holospray::domain::clock_sync::ClockSync::new(
            crate::HEADSET_CLOCK_WINDOW_S,
        ));
        Ok(Self { addr, tls, shared, accept: Some(accept), clock })
    }

    /// Texel broadcasts so far (a client that joined before them has its `seq` = 1 + this).
    pub fn texels_broadcast(&self) -> u64 {
        self.shared.texels_broadcast.load(Ordering::Relaxed)
    }
}

impl Transport for Server {
    fn map_clock(&self, poses: &mut dyn Iterator<Item = (f64, std::time::Instant)>) -> f64 {
        match self.clock.lock() {
            Ok(mut c) => c.observe_batch(poses),
            Err(_) => 0.0,
        }
    }

    fn events(&self) -> Vec<Event> {
        self.shared.events.lock().map(|mut q| q.drain(..).collect()).unwrap_or_default()
    }

    fn clients(&self) -> Vec<u32> {
        self.shared.clients.lock().map(|c| c.iter().map(|c| c.id).collect()).unwrap_or_default()
    }

    fn has_clients(&self) -> bool {
        self.shared.clients.lock().is_ok_and(|c| !c.is_empty())
    }

    fn bytes_sent(&self) -> u64 {
        self.shared.bytes_sent.load(Ordering::Relaxed)
    }

    /// Never blocks: a client whose queue is full misses `msg` and is marked behind.
    fn send(&self, msg: &Outgoing, only: Option<u32>) {
        let Ok(clients) = self.shared.clients.lock() else { return };
        if let (Outgoing::Texels(_), None) = (msg, only) {
            self.shared.texels_broadcast.fetch_add(1, Ordering::Relaxed);
        }
        // Encoded once; a texel message gets each client's own `seq` (bytes 1..5).
        let shared = match msg {
            Outgoing::Text(t) => Some(Message::Text(t.as_ref().into())),
            Outgoing::Binary(b) => Some(Message::Binary(tungstenite::Bytes::copy_from_slice(b))),
            Outgoing::Texels(_) => None,
        };
        let texels = match msg {
            Outgoing::Texels(r) => Some(r.encode()),
            _ => None,
        };
        for c in clients.iter().filter(|c| only.is_none_or(|id| id == c.id)) {
            let stamped = match (&shared, &texels) {
                (Some(m), _) => m.clone(),
                (None, Some(bytes)) => {
                    let seq = c.seq.fetch_add(1, Ordering::Relaxed) + 1;
                    let mut b = bytes.clone();
                    b[1..5].copy_from_slice(&seq.to_le_bytes());
                    Message::Binary(b.into())
                }
                (None, None) => continue,
            };
            match c.tx.try_send(stamped) {
                Ok(()) => {
                    c.queued.fetch_add(1, Ordering::Relaxed);
                }
                Err(TrySendError::Full(_)) => c.behind.store(true, Ordering::Relaxed),
                Err(TrySendError::Disconnected(_)) => {}
            }
        }
    }

    /// Those that missed a message and now have room for a full refresh.
    fn take_behind(&self) -> Vec<u32> {
        let Ok(clients) = self.shared.clients.lock() else { return Vec::new() };
        clients
            .iter()
            .filter(|c| {
                c.behind.load(Ordering::Relaxed) && c.queued.load(Ordering::Relaxed) < QUEUE / 2
            })
            .filter_map(|c| c.behind.swap(false, Ordering::Relaxed).then_some(c.id))
            .collect()
    }

    /// Listening on all interfaces, the URL names the one with the default route (what a
    /// headset on the lab's network reaches).
    fn url(&self, token: &str) -> Option<String> {
        let mut addr = self.addr;
        if addr.ip().is_unspecified()
            && let Some(ip) = crate::tls::primary_ip()
        {
            addr.set_ip(ip);
        }
        let scheme = if self.tls { "https" } else { "http" };
        Some(format!("{scheme}://{addr}/#token={token}"))
    }

    fn describe(&self) -> String {
        let (page, ws) = if self.tls { ("HTTPS", "WSS") } else { ("HTTP", "WebSocket") };
        format!("WebXR page ({page}) and {ws} on {}", self.addr)
    }
}

impl std::fmt::Debug for Server {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Server")
            .field("addr", &self.addr)
            .field("clients", &self.clients())
            .finish()
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.accept.take() {
            let _ = t.join();
        }
    }
}

/// A connection's byte stream: plain TCP or TLS over it.
trait Conn: Read + Write {
    fn tcp(&self) -> &TcpStream;
}

impl Conn for TcpStream {
    fn tcp(&self) -> &TcpStream {
        self
    }
}

impl Conn for rustls::StreamOwned<rustls::ServerConnection, TcpStream> {
    fn tcp(&self) -> &TcpStream {
        &self.sock
    }
}

/// A stream whose first bytes (the request head, already read to route it) are read again.
struct Replay<S> {
    head: Vec<u8>,
    at: usize,
    inner: S,
}

impl<S: Conn> Read for Replay<S> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if self.at < self.head.len() {
            let n = buf.len().min(self.head.len() - self.at);
            buf[..n].copy_from_slice(&self.head[self.at..self.at + n]);
            self.at += n;
            return Ok(n);
        }
        self.inner.read(buf)
    }
}

impl<S: Conn> Write for Replay<S> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.inner.write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

impl<S: Conn> Conn for Replay<S> {
    fn tcp(&self) -> &TcpStream {
        self.inner.tcp()
    }
}

/// The longest request head read.
const MAX_HEAD: usize = 8192;

/// How long a connection has, from its accept, for its TLS handshake and its request head. A
/// browser sends both in milliseconds; a client that trickles them (a byte every few seconds
/// keeps each read inside its timeout) would otherwise hold its connection's thread for as long
/// as it liked.
pub const HEAD_DEADLINE: Duration = Duration::from_secs(10);

/// The socket's read timeout for the rest of `deadline`, at most 5 s; `false` once it is past.
fn time_left(tcp: &TcpStream, deadline: Instant) -> bool {
    let left = deadline.saturating_duration_since(Instant::now());
    if left.is_zero() {
        return false;
    }
    let _ = tcp.set_read_timeout(Some(left.min(Duration::from_secs(5))));
    true
}

/// A read that found nothing within the socket's timeout, or was interrupted: try again.
fn retry(e: &std::io::Error) -> bool {
    use std::io::ErrorKind::{Interrupted, TimedOut, WouldBlock};
    matches!(e.kind(), WouldBlock | TimedOut | Interrupted)
}

/// The TLS handshake, one record read at a time so that `deadline` holds between them
/// (rustls's `complete_io` reads until the handshake is done, however slowly it comes).
fn handshake(conn: &mut rustls::ServerConnection, tcp: &mut TcpStream, deadline: Instant) -> bool {
    loop {
        while conn.wants_write() {
            if conn.write_tls(tcp).is_err() {
                return false;
            }
        }
        if !conn.is_handshaking() {
            return true;
        }
        if !time_left(tcp, deadline) {
            return false;
        }
        match conn.read_tls(tcp) {
            Ok(0) => return false,
            Ok(_) => {}
            Err(e) if retry(&e) => continue,
            Err(_) => return false,
        }
        if conn.process_new_packets().is_err() {
            // The alert saying why, then the close.
            while conn.wants_write() && conn.write_tls(tcp).is_ok() {}
            return false;
        }
    }
}

/// One connection: the page over HTTP(S), or the link over a WebSocket.
fn connection(mut stream: TcpStream, peer: SocketAddr, shared: &Shared, config: &ServerConfig) {
    let deadline = Instant::now() + HEAD_DEADLINE;
    let _ = stream.set_nonblocking(false);
    // Small messages (poses, texel batches) go out at once, not held for Nagle's algorithm.
    let _ = stream.set_nodelay(true);
    let _ = stream.set_read_timeout(Some(Duration::from_secs(5)));
    let _ = stream.set_write_timeout(Some(Duration::from_secs(5)));
    match &config.tls {
        None => routed(stream, peer, shared, config, deadline),
        Some(tls) => {
            // A TLS connection opens with a handshake record (0x16); a browser sent to
            // http:// on this port gets a plain reply saying where to go.
            let mut first = [0u8; 1];
            match stream.peek(&mut first) {
                Ok(1) if first[0] == 0x16 => {}
                Ok(1) => return plain_to_https(stream),
                _ => return,
            }
            let Ok(mut conn) = rustls::ServerConnection::new(tls.clone()) else { return };
            if !handshake(&mut conn, &mut stream, deadline) {
                return;
            }
            routed(rustls::StreamOwned::new(conn, stream), peer, shared, config, deadline);
        }
    }
}

/// Reads the request head (by `deadline`) and hands the connection to the page or the link.
fn routed<S: Conn>(
    mut stream: S,
    peer: SocketAddr,
    shared: &Shared,
    config: &ServerConfig,
    deadline: Instant,
) {
    let mut head = Vec::with_capacity(1024);
    let mut buf = [0u8; 1024];
    while !head.windows(4).any(|w| w == b"\r\n\r\n") {
        if !time_left(stream.tcp(), deadline) {
            return;
        }
        match stream.read(&mut buf) {
            Ok(0) | Err(_) => return,
            Ok(n) => head.extend_from_slice(&buf[..n]),
        }
        if head.len() > MAX_HEAD {
            return http(stream, None, config);
        }
    }
    let _ = stream.tcp().set_read_timeout(Some(Duration::from_secs(5)));
    let text = String::from_utf8_lossy(&head).to_ascii_lowercase();
    if text.contains("upgrade: websocket") {
        websocket(Replay { head, at: 0, inner: stream }, peer, shared, config);
    } else {
        http(stream, Some(&text), config);
    }
}

/// Plain HTTP on the HTTPS port: a redirect to the same address over HTTPS.
fn plain_to_https(mut stream: TcpStream) {
    let mut buf = [0u8; MAX_HEAD];
    let n = stream.read(&mut buf).unwrap_or(0);
    let head = String::from_utf8_lossy(&buf[..n]);
    let host = head
        .lines()
        .find_map(|l| l.strip_prefix("Host:").or_else(|| l.strip_prefix("host:")))
        .map(str::trim)
        .filter(|h| h.chars().all(|c| c.is_ascii_alphanumeric() || ".:-[]".contains(c)));
    let path = head.split_whitespace().nth(1).filter(|p| p.starts_with('/')).unwrap_or("/");
    let body = "this port speaks HTTPS: open the https:// address\n";
    let location = host.map(|h| format!("location: https://{h}{path}\r\n")).unwrap_or_default();
    let reply = format!(
        "HTTP/1.1 301 Moved Permanently\r\n{location}content-type: text/plain\r\ncontent-length: \
         {}\r\nconnection: close\r\n\r\n{body}",
        body.len()
    );
    let _ = stream.write_all(reply.as_bytes());
}

fn http<S: Conn>(mut stream: S, head: Option<&str>, config: &ServerConfig) {
    let head = head.unwrap_or("");
    let path = head.split_whitespace().nth(1).unwrap_or("/");
    let path = path.split(['?', '#']).next().unwrap_or("/");
    let (status, kind, body) = match (head.starts_with("get "), path) {
        _ if head.is_empty() => ("431 Request Header Fields Too Large", "text/plain", "too long\n"),
        (true, "/" | "/index.html") => ("200 OK", "text/html; charset=utf-8", config.page),
        (true, _) => ("404 Not Found", "text/plain", "not found\n"),
        (false, _) => ("405 Method Not Allowed", "text/plain", "GET only\n"),
    };
    let reply = format!(
        "HTTP/1.1 {status}\r\ncontent-type: {kind}\r\ncontent-length: {}\r\ncache-control: \
         no-store\r\nconnection: close\r\n\r\n{body}",
        body.len()
    );
    let _ = stream.write_all(reply.as_bytes());
    let _ = stream.flush();
}

/// A read that found nothing within the socket's timeout (retry), not a failure.
fn timed_out(e: &tungstenite::Error) -> bool {
    matches!(e, tungstenite::Error::Io(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut))
}

fn close<S: Conn>(ws: &mut WebSocket<S>, code: CloseCode, reason: &str) {
    let mut r = reason.to_string();
    r.truncate(120);
    let _ = ws.close(Some(CloseFrame { code, reason: r.into() }));
    // Let the close frame go out (bounded).
    let deadline = Instant::now() + Duration::from_millis(500);
    while Instant::now() < deadline {
        match ws.read() {
            Ok(_) => {}
            Err(e) if timed_out(&e) => {}
            Err(_) => break,
        }
    }
}

/// The link's WebSocket limits: a client's frame and message at most
/// [`protocol::MAX_CLIENT_MESSAGE`] bytes (a longer one ends the connection with code 1009
/// before it is buffered).
#[must_use]
pub fn ws_config() -> WebSocketConfig {
    WebSocketConfig::default()
        .max_message_size(Some(protocol::MAX_CLIENT_MESSAGE))
        .max_frame_size(Some(protocol::MAX_CLIENT_MESSAGE))
}

fn websocket<S: Conn>(stream: S, peer: SocketAddr, shared: &Shared, config: &ServerConfig) {
    let Ok(mut ws) = tungstenite::accept_with_config(stream, Some(ws_config())) else { return };
    let _ = ws.get_ref().tcp().set_read_timeout(Some(POLL));
    // The hello first.
    let deadline = Instant::now() + HELLO_TIMEOUT;
    loop {
        if Instant::now() > deadline {
            return close(&mut ws, CloseCode::Policy, "no hello within 5 s");
        }
        match ws.read() {
            Ok(Message::Text(t)) => match protocol::parse_client(t.as_str()) {
                Ok(ClientMessage::Hello { version, token }) => {
                    if version != protocol::VERSION {
                        let why = format!(
                            "protocol version {version}: this server speaks {}",
                            protocol::VERSION
                        );
                        return close(&mut ws, CloseCode::Protocol, &why);
                    }
                    if token != config.token {
                        return close(&mut ws, CloseCode::Policy, "pairing token refused");
                    }
                    break;
                }
                Ok(_) => return close(&mut ws, CloseCode::Policy, "say hello first"),
                Err(r) => return close(&mut ws, CloseCode::Invalid, &r.to_string()),
            },
            Ok(Message::Binary(_)) => {
                return close(&mut ws, CloseCode::Unsupported, &Refusal::Binary.to_string());
            }
            Ok(_) => {}
            Err(e) if timed_out(&e) => {}
            Err(_) => return,
        }
    }
    let id = shared.next_id.fetch_add(1, Ordering::Relaxed) + 1;
    let (tx, rx): (SyncSender<Message>, Receiver<Message>) = sync_channel(QUEUE);
    let queued = Arc::new(AtomicUsize::new(0));
    {
        let Ok(mut clients) = shared.clients.lock() else { return };
        if clients.len() >= config.max_clients {
            drop(clients);
            let why = format!("{} clients already connected", config.max_clients);
            return close(&mut ws, CloseCode::Again, &why);
        }
        clients.push(Client {
            id,
            tx,
            behind: Arc::new(AtomicBool::new(false)),
            seq: Arc::new(AtomicU32::new(0)),
            queued: queued.clone(),
        });
    }
    shared.event(Event::Joined { client: id, peer: peer.to_string() });
    let reason = serve(&mut ws, id, &rx, &queued, shared);
    if let Ok(mut clients) = shared.clients.lock() {
        clients.retain(|c| c.id != id);
    }
    shared.event(Event::Left { client: id, reason });
}

/// The joined client's loop: its queue out, its messages in. Returns why it ended.
fn serve<S: Conn>(
    ws: &mut WebSocket<S>,
    id: u32,
    rx: &Receiver<Message>,
    queued: &AtomicUsize,
    shared: &Shared,
) -> String {
    loop {
        if shared.stop.load(Ordering::Relaxed) {
            close(ws, CloseCode::Away, "holospray is stopping");
            return "server stopping".into();
        }
        // Everything queued goes out.
        while let Ok(msg) = rx.try_recv() {
            queued.fetch_sub(1, Ordering::Relaxed);
            let n = msg.len();
            if let Err(e) = ws.send(msg) {
                return format!("write failed: {e}");
            }
            shared.bytes_sent.fetch_add(n as u64, Ordering::Relaxed);
        }
        match ws.read() {
            Ok(Message::Text(t)) => match protocol::parse_client(t.as_str()) {
                Ok(ClientMessage::Pose { t, p, q }) => shared.event(Event::Pose {
                    client: id,
                    t,
                    pose: protocol::WirePose { p, q },
                    arrived: std::time::Instant::now(),
                }),
                Ok(ClientMessage::Refresh {}) => shared.event(Event::Refresh { client: id }),
                Ok(ClientMessage::Clock { id: probe, t }) => {
                    // Answered here, not by the frame loop: the round trip is the network's.
                    let server = holospray::domain::clock_sync::wall_seconds(Instant::now());
                    let answer = protocol::ServerMessage::Clock { id: probe, t, server };
                    if let Err(e) = ws.send(Message::text(answer.to_json())) {
                        return format!("write failed: {e}");
                    }
                }
                Ok(ClientMessage::Anchor { uuid, p, q, restored }) => shared.event(Event::Anchor {
                    client: id,
                    uuid,
                    pose: protocol::WirePose { p, q },
                    restored,
                }),
                Ok(ClientMessage::Session(report)) => {
                    shared.event(Event::Session { client: id, report })
                }
                Ok(ClientMessage::Hello { .. }) => {
                    close(ws, CloseCode::Policy, "hello twice");
                    return "hello twice".into();
                }
                Err(r) => {
                    let why = r.to_string();
                    close(ws, CloseCode::Invalid, &why);
                    return why;
                }
            },
            Ok(Message::Binary(_)) => {
                let why = Refusal::Binary.to_string();
                close(ws, CloseCode::Unsupported, &why);
                return why;
            }
            Ok(Message::Close(_)) => return "closed by the client".into(),
            Ok(_) => {}
            Err(e) if timed_out(&e) => {}
            Err(tungstenite::Error::Capacity(e)) => {
                let why = format!("message too large ({e})");
                close(ws, CloseCode::Size, &why);
                return why;
            }
            Err(e) => return format!("connection lost: {e}"),
        }
    }
}
