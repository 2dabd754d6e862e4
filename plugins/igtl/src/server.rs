//! The TRANSFORM server: an accept thread, and per client a writer thread fed by a bounded queue
//! and a reader thread that discards what the client sends and notices when it leaves.

use crate::message::{encode_transform, DeviceName, TransformMessage, TRANSFORM_MESSAGE_LEN};
use nalgebra::{Matrix3, Vector3};
use std::collections::VecDeque;
use std::io::{self, ErrorKind, Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering::Relaxed};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::{self, JoinHandle};
use std::time::Duration;

/// How often the accept thread looks for new connections, reaps departed clients and checks for
/// a stop.
const ACCEPT_POLL: Duration = Duration::from_millis(5);
/// The longest a writer stays in one blocked `write` before it checks whether it should stop.
const WRITE_SLICE: Duration = Duration::from_millis(100);

/// Server settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServerConfig {
    /// Messages queued per client before the oldest is dropped (at least 1). Default 64: 64 ms of
    /// poses at 1 kHz, 6.8 kB.
    pub queue_capacity: usize,
    /// Clients served at once; a connection beyond it is closed on accept. Default 16.
    pub max_clients: usize,
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            queue_capacity: 64,
            max_clients: 16,
        }
    }
}

/// What the server has done so far.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ServerStats {
    /// Clients connected now.
    pub clients: usize,
    /// Clients accepted since the start (refused ones not counted).
    pub accepted: u64,
    /// Connections closed on accept because `max_clients` were connected.
    pub refused: u64,
    /// Poses given to [`TransformServer::send`].
    pub poses: u64,
    /// Messages written to a client's socket, summed over clients (present and past).
    pub sent: u64,
    /// Messages dropped from a full client queue, summed over clients (present and past).
    pub dropped: u64,
    /// Each connected client.
    pub per_client: Vec<ClientStats>,
}

/// One connected client.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ClientStats {
    /// Its address.
    pub peer: SocketAddr,
    /// Messages written to its socket.
    pub sent: u64,
    /// Messages dropped because its queue was full.
    pub dropped: u64,
    /// Messages waiting in its queue.
    pub queued: usize,
}

/// Streams poses as OpenIGTLink TRANSFORM messages to every connected client.
///
/// [`send`](Self::send) encodes the message once and copies it into each client's bounded queue;
/// it never waits for the network. Each client has a writer thread that writes everything queued
/// in one `write`; when a client does not read, its socket buffer fills, its writer blocks, its
/// queue fills, and each new pose then evicts the oldest queued one (counted as dropped): the
/// newest poses are kept. Other clients are not affected. A client that closes its connection or
/// whose socket fails is removed. Dropping the server closes every socket and joins every thread.
pub struct TransformServer {
    shared: Arc<Shared>,
    device_name: DeviceName,
    local_addr: SocketAddr,
    accept_thread: Option<JoinHandle<()>>,
}

struct Shared {
    config: ServerConfig,
    stop: AtomicBool,
    clients: Mutex<Vec<ClientEntry>>,
    accepted: AtomicU64,
    refused: AtomicU64,
    poses: AtomicU64,
    sent: AtomicU64,
    dropped: AtomicU64,
}

struct ClientEntry {
    client: Arc<Client>,
    writer: JoinHandle<()>,
    reader: JoinHandle<()>,
}

struct Client {
    peer: SocketAddr,
    /// A handle on the socket for `shutdown`, which wakes the reader and writer threads.
    socket: TcpStream,
    closed: AtomicBool,
    queue: Mutex<Queue>,
    ready: Condvar,
    sent: AtomicU64,
    dropped: AtomicU64,
}

struct Queue {
    messages: VecDeque<TransformMessage>,
    closed: bool,
}

fn lock<T>(mutex: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panic elsewhere must not take the tracker's hot loop down with it.
    mutex.lock().unwrap_or_else(PoisonError::into_inner)
}

impl TransformServer {
    /// Listens on `addr` (port 0: an ephemeral port, see [`local_addr`](Self::local_addr)) and
    /// sends poses under `device_name` (1 to 20 bytes of printable ASCII, else `InvalidInput`).
    pub fn bind(addr: SocketAddr, device_name: &str) -> io::Result<Self> {
        Self::bind_with(addr, device_name, ServerConfig::default())
    }

    /// [`bind`](Self::bind) with settings.
    pub fn bind_with(
        addr: SocketAddr,
        device_name: &str,
        config: ServerConfig,
    ) -> io::Result<Self> {
        let device_name =
            DeviceName::new(device_name).map_err(|e| io::Error::new(ErrorKind::InvalidInput, e))?;
        if config.queue_capacity == 0 {
            return Err(io::Error::new(
                ErrorKind::InvalidInput,
                "OpenIGTLink server queue_capacity must be at least 1",
            ));
        }
        let listener = TcpListener::bind(addr)?;
        listener.set_nonblocking(true)?;
        let local_addr = listener.local_addr()?;
        let shared = Arc::new(Shared {
            config,
            stop: AtomicBool::new(false),
            clients: Mutex::new(Vec::new()),
            accepted: AtomicU64::new(0),
            refused: AtomicU64::new(0),
            poses: AtomicU64::new(0),
            sent: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
        });
        let accept_thread = {
            let shared = Arc::clone(&shared);
            thread::Builder::new()
                .name(format!("igtl-accept-{}", local_addr.port()))
                .spawn(move || accept_loop(&listener, &shared))?
        };
        Ok(Self {
            shared,
            device_name,
            local_addr,
            accept_thread: Some(accept_thread),
        })
    }

    /// The address listened on (with the actual port when bound to port 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }

    /// The device name the poses are sent under.
    pub fn device_name(&self) -> &str {
        self.device_name.as_str()
    }

    /// Sends one pose to every connected client: `position_m` in metres (sent in millimetres),
    /// `rotation` row-major (`rotation[i][j]` = R(i+1)(j+1); [`IDENTITY`](crate::IDENTITY) when
    /// orientation is not estimated), `timestamp_ns` nanoseconds since 1970 UTC (see
    /// [`unix_time_ns`](crate::unix_time_ns)). Does not allocate and does not wait for any socket: it takes
    /// the client list's lock, and per client that client's queue lock (held only for a copy by
    /// this thread and its writer), and wakes that client's writer.
    pub fn send(&self, position_m: [f64; 3], rotation: [[f64; 3]; 3], timestamp_ns: u64) {
        let message = encode_transform(&self.device_name, position_m, rotation, timestamp_ns);
        self.send_message(&message);
    }

    /// [`send_pose`](Self::send_pose) under another device name than the server's (one
    /// transform per tracked magnet).
    pub fn send_pose_as(
        &self,
        device_name: &DeviceName,
        position_m: &Vector3<f64>,
        rotation: &Matrix3<f64>,
        timestamp_ns: u64,
    ) {
        let r = |i: usize| [rotation[(i, 0)], rotation[(i, 1)], rotation[(i, 2)]];
        let message = encode_transform(
            device_name,
            [position_m.x, position_m.y, position_m.z],
            [r(0), r(1), r(2)],
            timestamp_ns,
        );
        self.send_message(&message);
    }

    /// [`send`](Self::send) with nalgebra types.
    pub fn send_pose(&self, position_m: &Vector3<f64>, rotation: &Matrix3<f64>, timestamp_ns: u64) {
        let r = |i: usize| [rotation[(i, 0)], rotation[(i, 1)], rotation[(i, 2)]];
        self.send(
            [position_m.x, position_m.y, position_m.z],
            [r(0), r(1), r(2)],
            timestamp_ns,
        );
    }

    /// Sends an already encoded message (see [`encode_transform`]) to every connected client.
    pub fn send_message(&self, message: &TransformMessage) {
        self.shared.poses.fetch_add(1, Relaxed);
        let clients = lock(&self.shared.clients);
        for entry in clients.iter() {
            entry.client.push(message, &self.shared);
        }
    }

    /// Messages dropped from full client queues so far, summed over clients: one atomic load.
    pub fn dropped(&self) -> u64 {
        self.shared.dropped.load(Relaxed)
    }

    /// Clients connected, messages sent and dropped (totals and per client).
    pub fn stats(&self) -> ServerStats {
        let per_client: Vec<ClientStats> = lock(&self.shared.clients)
            .iter()
            .filter(|e| !e.client.closed.load(Relaxed))
            .map(|e| ClientStats {
                peer: e.client.peer,
                sent: e.client.sent.load(Relaxed),
                dropped: e.client.dropped.load(Relaxed),
                queued: lock(&e.client.queue).messages.len(),
            })
            .collect();
        ServerStats {
            clients: per_client.len(),
            accepted: self.shared.accepted.load(Relaxed),
            refused: self.shared.refused.load(Relaxed),
            poses: self.shared.poses.load(Relaxed),
            sent: self.shared.sent.load(Relaxed),
            dropped: self.shared.dropped.load(Relaxed),
            per_client,
        }
    }
}

impl Drop for TransformServer {
    fn drop(&mut self) {
        self.shared.stop.store(true, Relaxed);
        if let Some(accept) = self.accept_thread.take() {
            let _ = accept.join(); // closes the listener
        }
        let clients = std::mem::take(&mut *lock(&self.shared.clients));
        for entry in &clients {
            entry.client.close();
        }
        for entry in clients {
            entry.join();
        }
    }
}

impl Client {
    /// Queues `message`, evicting the oldest queued one when full.
    fn push(&self, message: &TransformMessage, shared: &Shared) {
        {
            let mut queue = lock(&self.queue);
            if queue.closed {
                return;
            }
            if queue.messages.len() >= shared.config.queue_capacity {
                queue.messages.pop_front();
                self.dropped.fetch_add(1, Relaxed);
                shared.dropped.fetch_add(1, Relaxed);
            }
            queue.messages.push_back(*message);
        }
        self.ready.notify_one();
    }

    /// Marks the client gone and wakes its threads (idempotent).
    fn close(&self) {
        if self.closed.swap(true, Relaxed) {
            return;
        }
        lock(&self.queue).closed = true;
        self.ready.notify_all();
        let _ = self.socket.shutdown(Shutdown::Both);
    }
}

impl ClientEntry {
    fn join(self) {
        let _ = self.writer.join();
        let _ = self.reader.join();
    }
}

fn accept_loop(listener: &TcpListener, shared: &Arc<Shared>) {
    while !shared.stop.load(Relaxed) {
        match listener.accept() {
            Ok((stream, peer)) => {
                let connected = lock(&shared.clients)
                    .iter()
                    .filter(|e| !e.client.closed.load(Relaxed))
                    .count();
                let full = connected >= shared.config.max_clients;
                if full {
                    shared.refused.fetch_add(1, Relaxed);
                    let _ = stream.shutdown(Shutdown::Both);
                } else if let Ok(entry) = start_client(stream, peer, shared) {
                    shared.accepted.fetch_add(1, Relaxed);
                    lock(&shared.clients).push(entry);
                }
                continue; // look for the next one at once
            }
            Err(e) if e.kind() == ErrorKind::Interrupted => continue,
            // WouldBlock: nothing to accept; anything else (a connection reset before accept,
            // out of file descriptors) is retried after the pause too.
            Err(_) => {}
        }
        reap(shared);
        thread::sleep(ACCEPT_POLL);
    }
}

/// Removes the clients that have gone and joins their threads.
fn reap(shared: &Shared) {
    let gone: Vec<ClientEntry> = {
        let mut clients = lock(&shared.clients);
        if !clients.iter().any(|e| e.client.closed.load(Relaxed)) {
            return;
        }
        let (gone, kept) = std::mem::take(&mut *clients)
            .into_iter()
            .partition(|e| e.client.closed.load(Relaxed));
        *clients = kept;
        gone
    };
    for entry in gone {
        entry.join();
    }
}

fn start_client(
    stream: TcpStream,
    peer: SocketAddr,
    shared: &Arc<Shared>,
) -> io::Result<ClientEntry> {
    stream.set_nonblocking(false)?;
    stream.set_nodelay(true)?;
    stream.set_write_timeout(Some(WRITE_SLICE))?;
    let client = Arc::new(Client {
        peer,
        socket: stream.try_clone()?,
        closed: AtomicBool::new(false),
        queue: Mutex::new(Queue {
            messages: VecDeque::with_capacity(shared.config.queue_capacity),
            closed: false,
        }),
        ready: Condvar::new(),
        sent: AtomicU64::new(0),
        dropped: AtomicU64::new(0),
    });
    let reader_stream = stream.try_clone()?;
    let writer = {
        let (client, shared) = (Arc::clone(&client), Arc::clone(shared));
        thread::Builder::new()
            .name(format!("igtl-write-{peer}"))
            .spawn(move || {
                write_loop(stream, &client, &shared);
                client.close();
            })?
    };
    let reader = {
        let client = Arc::clone(&client);
        thread::Builder::new()
            .name(format!("igtl-read-{peer}"))
            .spawn(move || {
                read_loop(reader_stream, &client);
                client.close();
            })
    };
    match reader {
        Ok(reader) => Ok(ClientEntry {
            client,
            writer,
            reader,
        }),
        Err(e) => {
            client.close();
            let _ = writer.join();
            Err(e)
        }
    }
}

/// Writes whatever is queued, in one go, until the client is closed or its socket fails.
fn write_loop(mut stream: TcpStream, client: &Client, shared: &Shared) {
    let mut batch: Vec<u8> =
        Vec::with_capacity(shared.config.queue_capacity * TRANSFORM_MESSAGE_LEN);
    loop {
        let count = {
            let mut queue = lock(&client.queue);
            while queue.messages.is_empty() && !queue.closed {
                queue = client
                    .ready
                    .wait(queue)
                    .unwrap_or_else(PoisonError::into_inner);
            }
            if queue.closed {
                return;
            }
            batch.clear();
            let count = queue.messages.len();
            for message in queue.messages.drain(..) {
                batch.extend_from_slice(&message);
            }
            count
        };
        if write_all(&mut stream, &batch, client).is_err() {
            return;
        }
        client.sent.fetch_add(count as u64, Relaxed);
        shared.sent.fetch_add(count as u64, Relaxed);
    }
}

/// `write_all` that survives the write timeout without losing message framing, and gives up
/// when the client is closed.
fn write_all(stream: &mut TcpStream, mut bytes: &[u8], client: &Client) -> io::Result<()> {
    while !bytes.is_empty() {
        if client.closed.load(Relaxed) {
            return Err(ErrorKind::NotConnected.into());
        }
        match stream.write(bytes) {
            Ok(0) => return Err(ErrorKind::WriteZero.into()),
            Ok(n) => bytes = &bytes[n..],
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
                ) => {}
            Err(e) => return Err(e),
        }
    }
    Ok(())
}

/// Discards what the client sends (a receiver may send status or query messages) until it closes
/// the connection or the socket fails.
fn read_loop(mut stream: TcpStream, client: &Client) {
    let mut buffer = [0u8; 4096];
    while !client.closed.load(Relaxed) {
        match stream.read(&mut buffer) {
            Ok(0) => return,
            Ok(_) => {}
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(_) => return,
        }
    }
}
