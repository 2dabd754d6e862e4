//! OpenIGTLink: streams tracked magnet poses as TRANSFORM messages to 3D Slicer (OpenIGTLinkIF)
//! and PLUS (`OpenIGTLinkTracker`), which connect to it as clients; registered as the sink
//! `openigtlink` ([`sink`]).
//!
//! ```
//! use magtrack_igtl::{unix_time_ns, TransformServer, DEFAULT_DEVICE_NAME, IDENTITY};
//! use std::net::{Ipv4Addr, SocketAddr};
//!
//! // Port 0 for the example; a real sink listens on DEFAULT_PORT (18944), Slicer's default.
//! let server = TransformServer::bind((Ipv4Addr::LOCALHOST, 0).into(), DEFAULT_DEVICE_NAME)?;
//! println!("OpenIGTLink on {}", server.local_addr());
//! // In the tracker's loop: position in metres, row-major rotation (identity when orientation
//! // is not estimated), nanoseconds since 1970 (the pose's timestamp, on the host clock the
//! // drivers stamp with). Returns at once whatever the clients do.
//! let t_ns = unix_time_ns(std::time::SystemTime::now());
//! server.send([0.01, -0.02, 0.25], IDENTITY, t_ns);
//! assert_eq!(server.stats().poses, 1);
//! # Ok::<(), std::io::Error>(())
//! ```
//!
//! # Messages
//!
//! Each pose is one 106-byte message ([`encode_transform`]): a version-1 header (type `TRANSFORM`,
//! the device name, the timestamp as 32.32 fixed-point seconds since 1970, body size 48, the
//! CRC-64/ECMA-182 of the body) and 12 big-endian `f32`: the rotation column by column
//! (R11 R21 R31 R12 R22 R32 R13 R23 R33), then the translation in millimetres. Slicer creates or
//! updates a transform node named after the device name; PLUS expects names `<From>To<To>`, hence
//! the default [`DEFAULT_DEVICE_NAME`] `MagnetToTracker`.
//!
//! # Threads and the drop policy
//!
//! One accept thread (polling every 5 ms, so that a stop is seen promptly), and per client one
//! writer thread and one reader thread. [`TransformServer::send`] encodes once, copies the message
//! into each client's bounded queue ([`ServerConfig::queue_capacity`], 64 by default) and wakes
//! its writer: it does not allocate and never waits on a socket, so a slow client cannot slow the
//! tracker. A writer writes everything queued in one `write`. A client that stops reading fills
//! its socket buffer, then its queue; from then on each new pose evicts the oldest queued one,
//! counted in [`ClientStats::dropped`] and [`ServerStats::dropped`], so what it gets when it reads
//! again is what was already in the socket buffer and then the newest poses. A client that
//! closes the connection (its reader sees end of stream) or whose socket fails is removed at once
//! from [`TransformServer::stats`] and its threads are joined by the accept thread. What a client
//! sends is read and discarded. A client that connects late gets the poses sent after it was
//! accepted. Connections beyond [`ServerConfig::max_clients`] (16) are closed on accept. Dropping
//! the server stops the accept thread, shuts every client socket down (which wakes a writer
//! blocked on a stalled client) and joins every thread.
//!
//! # Why not the `openigtlink-rust` crate
//!
//! `openigtlink-rust` 0.4.1 was evaluated first. Its CRC is right (the table of `igtl_util.c`:
//! MSB-first polynomial 0x42F0E1EBA9EA3693, initial value 0, no final xor; it gives the check
//! value 0x6C40DF5F0B497347) and so is its TRANSFORM encoding (column by column, big-endian; the
//! struct's doc comment says "row-major", the code does not). But it is not light: it has no
//! optional features and pulls in 57 crates (65 with build dependencies), among them tokio with
//! every feature, rustls on aws-lc-rs (a C library built with cmake), tracing-subscriber (a
//! logging backend, in a library) and a second thiserror major version. And it does not do the part that matters here: its servers
//! (`IgtlServer`, `AsyncIgtlServer`) accept one connection at a time and `send` is a blocking
//! `write_all` to that connection, with no fan-out to many clients, no queue and no drop policy;
//! its headers are version 2. Those would all have to be written on top of it anyway. The wire
//! format of one TRANSFORM message is 106 bytes and a few lines, so this crate writes it over
//! `std::net` with the maintained `crc` crate (3.x, one dependency, `crc-catalog`), whose
//! `CRC_64_ECMA_182` has exactly OpenIGTLink's parameters and check value; the unit tests compare
//! it with a bitwise CRC written from the definition, and a hand-computed message.

#![warn(missing_docs)]

mod drop_watch;
pub mod message;
pub mod server;
pub mod sink;

pub use drop_watch::DropWatch;
pub use message::{
    crc64, encode_transform, igtl_timestamp, igtl_timestamp_to_ns, transform_body, unix_time_ns,
    DeviceName, DeviceNameError, Header, TransformBody, TransformMessage, DEFAULT_DEVICE_NAME,
    DEFAULT_PORT, DEVICE_NAME_LEN, HEADER_LEN, HEADER_VERSION, IDENTITY, TRANSFORM_BODY_LEN,
    TRANSFORM_MESSAGE_LEN, TRANSFORM_TYPE,
};
pub use server::{ClientStats, ServerConfig, ServerStats, TransformServer};
pub use sink::OpenIgtLink;

/// Links this crate's sink into a program that names nothing else of it. Never inlined, so the
/// reference reaches this crate.
#[inline(never)]
pub fn link() {}
