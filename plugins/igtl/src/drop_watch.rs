//! Saying, once per client, that an OpenIGTLink client has fallen behind: the server then drops
//! the oldest poses queued for it (counted in its [`ClientStats`](crate::ClientStats)), which
//! keeps the tracker from waiting on it but should not go unsaid.

use crate::TransformServer;
use std::net::SocketAddr;
use std::time::{Duration, Instant};

/// How often, at most, the clients are looked over while poses are being dropped: looking
/// gathers every client's figures, which a stalled client would otherwise make once per pose.
const LOOK_EVERY: Duration = Duration::from_secs(1);

/// Which clients have been said to fall behind.
#[derive(Debug, Default)]
pub struct DropWatch {
    /// The server's dropped count when last looked at.
    seen: u64,
    said: Vec<SocketAddr>,
    next_look: Option<Instant>,
}

impl DropWatch {
    /// After a send: the clients that started dropping poses since the last report, said once
    /// each, or `None`. Cheap (one atomic load) while nothing is dropped.
    pub fn look(&mut self, server: &TransformServer) -> Option<String> {
        let dropped = server.dropped();
        if dropped == self.seen {
            return None;
        }
        let now = Instant::now();
        if self.next_look.is_some_and(|next| now < next) {
            return None;
        }
        self.seen = dropped;
        self.next_look = Some(now + LOOK_EVERY);
        let behind: Vec<SocketAddr> = server
            .stats()
            .per_client
            .iter()
            .filter(|c| c.dropped > 0 && !self.said.contains(&c.peer))
            .map(|c| c.peer)
            .collect();
        if behind.is_empty() {
            return None;
        }
        self.said.extend(&behind);
        let peers: Vec<String> = behind.iter().map(SocketAddr::to_string).collect();
        Some(format!(
            "OpenIGTLink: client {} does not read as fast as poses come: the oldest poses queued for it are dropped (counted; the newest always goes, and the tracker never waits)",
            peers.join(", ")
        ))
    }
}
