//! The network bridge: an external driver program (OpenHaptics for a Touch, the Force
//! Dimension SDK, CHAI3D) sends the device's pose over UDP and receives the force to render.
//!
//! # Protocol, version 1
//!
//! One datagram per message, little-endian, fixed size. The client sends poses to the
//! runtime's port at its own rate (1 kHz or so); the runtime answers each haptic loop tick
//! with a force to the address the poses come from.
//!
//! Pose, client to runtime, 80 bytes:
//!
//! | offset | type | field |
//! |---|---|---|
//! | 0 | 4 bytes | magic `FSHP` |
//! | 4 | u16 | version, 1 |
//! | 6 | u16 | flags: bit 0, the client is leaving (the runtime then accepts a new client) |
//! | 8 | u32 | sequence number, +1 per packet (wraps) |
//! | 12 | u32 | reserved, 0 |
//! | 16 | u64 | client time, microseconds (echoed back, for the round trip) |
//! | 24 | 3 f64 | position of the instrument's origin, metres, scene frame |
//! | 48 | 4 f64 | orientation, unit quaternion `w, x, y, z` |
//!
//! Force, runtime to client, 80 bytes:
//!
//! | offset | type | field |
//! |---|---|---|
//! | 0 | 4 bytes | magic `FSHF` |
//! | 4 | u16 | version, 1 |
//! | 6 | u16 | flags, 0 |
//! | 8 | u32 | the runtime's sequence number |
//! | 12 | u32 | sequence number of the newest pose used |
//! | 16 | u64 | that pose's client time, microseconds |
//! | 24 | u64 | runtime time, microseconds since the session started |
//! | 32 | 3 f64 | force of the tissue on the instrument, newtons, scene frame |
//! | 56 | 3 f64 | its torque about the instrument's origin, N m |
//!
//! The runtime serves one client: the first whose valid pose arrives. Poses from another
//! address are refused (one log line per address) until that client leaves (flag bit 0) or
//! sends nothing for [`CLIENT_TIMEOUT_S`]. A pose whose sequence number is not newer than the
//! last one used (lost, duplicated or reordered packets) is dropped; a datagram of the wrong
//! size, magic or version, or with non-finite values or a zero quaternion, is dropped with a
//! log line. Nothing a client sends stops or stalls the physics: the socket is non-blocking
//! and each tick reads at most [`MAX_PACKETS_PER_TICK`] datagrams.

use std::net::{SocketAddr, UdpSocket};

use serde::Serialize;

use super::{DeviceError, DeviceLimits, HapticDevice};
use crate::contact::InstrumentPose;

/// Protocol version.
pub const VERSION: u16 = 1;
/// Pose datagram size, bytes.
pub const POSE_LEN: usize = 80;
/// Force datagram size, bytes.
pub const FORCE_LEN: usize = 80;
/// A client silent this long is forgotten, seconds.
pub const CLIENT_TIMEOUT_S: f64 = 1.0;
/// Datagrams read per haptic tick at most.
pub const MAX_PACKETS_PER_TICK: usize = 64;

/// A pose message.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PosePacket {
    /// Flags (bit 0: leaving).
    pub flags: u16,
    /// Sequence number.
    pub seq: u32,
    /// Client time, microseconds.
    pub client_time_us: u64,
    /// The pose.
    pub pose: InstrumentPose,
}

/// A force message.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForcePacket {
    /// The runtime's sequence number.
    pub seq: u32,
    /// The newest pose used.
    pub pose_seq: u32,
    /// That pose's client time, microseconds.
    pub client_time_us: u64,
    /// Runtime time, microseconds.
    pub runtime_time_us: u64,
    /// Force, newtons.
    pub force_n: [f64; 3],
    /// Torque, N m.
    pub torque_n_m: [f64; 3],
}

fn f64_at(b: &[u8], at: usize) -> f64 {
    f64::from_le_bytes(b[at..at + 8].try_into().unwrap_or([0; 8]))
}

impl PosePacket {
    /// The datagram.
    pub fn encode(&self) -> [u8; POSE_LEN] {
        let mut b = [0u8; POSE_LEN];
        b[0..4].copy_from_slice(b"FSHP");
        b[4..6].copy_from_slice(&VERSION.to_le_bytes());
        b[6..8].copy_from_slice(&self.flags.to_le_bytes());
        b[8..12].copy_from_slice(&self.seq.to_le_bytes());
        b[16..24].copy_from_slice(&self.client_time_us.to_le_bytes());
        for (k, v) in self.pose.position_m.iter().chain(&self.pose.orientation).enumerate() {
            b[24 + 8 * k..32 + 8 * k].copy_from_slice(&v.to_le_bytes());
        }
        b
    }

    /// Reads a datagram; the error says what was wrong.
    pub fn decode(b: &[u8]) -> Result<Self, String> {
        if b.len() != POSE_LEN {
            return Err(format!("expected a {POSE_LEN}-byte pose, got {} bytes", b.len()));
        }
        if &b[0..4] != b"FSHP" {
            return Err(format!("expected magic FSHP, got {:?}", String::from_utf8_lossy(&b[0..4])));
        }
        let version = u16::from_le_bytes([b[4], b[5]]);
        if version != VERSION {
            return Err(format!("expected protocol version {VERSION}, got {version}"));
        }
        let position_m = [f64_at(b, 24), f64_at(b, 32), f64_at(b, 40)];
        let q = [f64_at(b, 48), f64_at(b, 56), f64_at(b, 64), f64_at(b, 72)];
        if !position_m.iter().chain(&q).all(|v| v.is_finite()) {
            return Err("expected finite position and orientation".into());
        }
        let norm = q.iter().map(|c| c * c).sum::<f64>().sqrt();
        if !(norm > 1e-6) {
            return Err("expected a non-zero orientation quaternion".into());
        }
        Ok(Self {
            flags: u16::from_le_bytes([b[6], b[7]]),
            seq: u32::from_le_bytes([b[8], b[9], b[10], b[11]]),
            client_time_us: u64::from_le_bytes(b[16..24].try_into().unwrap_or([0; 8])),
            pose: InstrumentPose { position_m, orientation: q.map(|c| c / norm) },
        })
    }
}

impl ForcePacket {
    /// The datagram.
    pub fn encode(&self) -> [u8; FORCE_LEN] {
        let mut b = [0u8; FORCE_LEN];
        b[0..4].copy_from_slice(b"FSHF");
        b[4..6].copy_from_slice(&VERSION.to_le_bytes());
        b[8..12].copy_from_slice(&self.seq.to_le_bytes());
        b[12..16].copy_from_slice(&self.pose_seq.to_le_bytes());
        b[16..24].copy_from_slice(&self.client_time_us.to_le_bytes());
        b[24..32].copy_from_slice(&self.runtime_time_us.to_le_bytes());
        for (k, v) in self.force_n.iter().chain(&self.torque_n_m).enumerate() {
            b[32 + 8 * k..40 + 8 * k].copy_from_slice(&v.to_le_bytes());
        }
        b
    }

    /// Reads a datagram.
    pub fn decode(b: &[u8]) -> Option<Self> {
        if b.len() != FORCE_LEN || &b[0..4] != b"FSHF" || u16::from_le_bytes([b[4], b[5]]) != VERSION {
            return None;
        }
        Some(Self {
            seq: u32::from_le_bytes([b[8], b[9], b[10], b[11]]),
            pose_seq: u32::from_le_bytes([b[12], b[13], b[14], b[15]]),
            client_time_us: u64::from_le_bytes(b[16..24].try_into().ok()?),
            runtime_time_us: u64::from_le_bytes(b[24..32].try_into().ok()?),
            force_n: [f64_at(b, 32), f64_at(b, 40), f64_at(b, 48)],
            torque_n_m: [f64_at(b, 56), f64_at(b, 64), f64_at(b, 72)],
        })
    }
}

/// What the bridge received.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct BridgeCounts {
    /// Poses used.
    pub accepted: u64,
    /// Poses not newer than the last used (lost order, duplicates).
    pub stale: u64,
    /// Datagrams that are not valid poses.
    pub malformed: u64,
    /// Poses from an address other than the client's.
    pub refused: u64,
    /// Forces sent.
    pub sent: u64,
    /// Clients served.
    pub clients: u64,
}

/// The bridge as a [`HapticDevice`].
pub struct UdpDevice {
    socket: UdpSocket,
    limits: DeviceLimits,
    client: Option<SocketAddr>,
    last_seq: u32,
    last_client_time_us: u64,
    last_heard_s: f64,
    pose: Option<InstrumentPose>,
    seq: u32,
    refused_from: Vec<SocketAddr>,
    /// What was received.
    pub counts: BridgeCounts,
    /// Log lines (also written to standard error).
    pub log: Vec<String>,
}

impl UdpDevice {
    /// Listens on `addr` (port 0: any free port, see [`UdpDevice::local_addr`]).
    pub fn bind(addr: SocketAddr, limits: DeviceLimits) -> Result<Self, DeviceError> {
        let socket = UdpSocket::bind(addr)?;
        socket.set_nonblocking(true)?;
        Ok(Self {
            socket,
            limits,
            client: None,
            last_seq: 0,
            last_client_time_us: 0,
            last_heard_s: 0.0,
            pose: None,
            seq: 0,
            refused_from: Vec::new(),
            counts: BridgeCounts::default(),
            log: Vec::new(),
        })
    }

    /// The address it listens on.
    pub fn local_addr(&self) -> Result<SocketAddr, DeviceError> {
        Ok(self.socket.local_addr()?)
    }

    /// The client served now.
    pub fn client(&self) -> Option<SocketAddr> {
        self.client
    }

    fn say(&mut self, line: String) {
        eprintln!("udp bridge: {line}");
        // Keep the log bounded against a flood.
        if self.log.len() < 1000 {
            self.log.push(line);
        }
    }

    fn receive(&mut self, time_s: f64) {
        let mut buf = [0u8; 512];
        for _ in 0..MAX_PACKETS_PER_TICK {
            let (len, from) = match self.socket.recv_from(&mut buf) {
                Ok(r) => r,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                // An ICMP "port unreachable" from a client that left, or an oversized datagram,
                // shows up as an error on some systems: skip it (the loop is bounded).
                Err(_) => continue,
            };
            let packet = match PosePacket::decode(&buf[..len]) {
                Ok(p) => p,
                Err(what) => {
                    self.counts.malformed += 1;
                    if self.counts.malformed <= 10 || self.counts.malformed.is_power_of_two() {
                        self.say(format!("dropped a datagram from {from}: {what} ({} so far)", self.counts.malformed));
                    }
                    continue;
                }
            };
            match self.client {
                Some(c) if c != from => {
                    self.counts.refused += 1;
                    if !self.refused_from.contains(&from) && self.refused_from.len() < 64 {
                        self.refused_from.push(from);
                        self.say(format!("refused poses from {from}: serving {c}"));
                    }
                    continue;
                }
                Some(_) => {
                    if (packet.seq.wrapping_sub(self.last_seq) as i32) <= 0 {
                        self.counts.stale += 1;
                        continue;
                    }
                }
                None => {
                    self.client = Some(from);
                    self.counts.clients += 1;
                    self.say(format!("serving {from}"));
                }
            }
            self.last_seq = packet.seq;
            self.last_client_time_us = packet.client_time_us;
            self.last_heard_s = time_s;
            self.counts.accepted += 1;
            self.pose = Some(packet.pose);
            if packet.flags & 1 != 0 {
                self.say(format!("{from} left"));
                self.client = None;
            }
        }
        if self.client.is_some() && time_s - self.last_heard_s > CLIENT_TIMEOUT_S {
            let c = self.client.take();
            self.say(format!(
                "{} silent for {CLIENT_TIMEOUT_S} s: forgotten",
                c.map_or(String::new(), |c| c.to_string())
            ));
        }
    }
}

impl HapticDevice for UdpDevice {
    fn limits(&self) -> DeviceLimits {
        self.limits
    }

    fn read_pose(&mut self, time_s: f64) -> Option<InstrumentPose> {
        self.receive(time_s);
        self.pose
    }

    fn write_force(&mut self, time_s: f64, force_n: [f64; 3], torque_n_m: [f64; 3]) {
        let Some(client) = self.client else { return };
        self.seq = self.seq.wrapping_add(1);
        let p = ForcePacket {
            seq: self.seq,
            pose_seq: self.last_seq,
            client_time_us: self.last_client_time_us,
            runtime_time_us: (time_s * 1e6) as u64,
            force_n,
            torque_n_m,
        };
        // A full send buffer drops this force; the next tick sends a newer one.
        if self.socket.send_to(&p.encode(), client).is_ok() {
            self.counts.sent += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use std::time::{Duration, Instant};

    use super::*;

    fn pose(z: f64) -> InstrumentPose {
        InstrumentPose { position_m: [0.0, 0.0, z], orientation: [1.0, 0.0, 0.0, 0.0] }
    }

    fn send(from: &UdpSocket, to: SocketAddr, seq: u32, z: f64) {
        let p = PosePacket { flags: 0, seq, client_time_us: u64::from(seq), pose: pose(z) };
        from.send_to(&p.encode(), to).expect("send");
    }

    /// Reads until the device's counts reach `accepted + stale + malformed + refused == n`
    /// (loopback delivery is not instantaneous), at most a second.
    fn read_until(dev: &mut UdpDevice, n: u64, t: &mut f64) -> Option<InstrumentPose> {
        let start = Instant::now();
        let mut last = None;
        while start.elapsed() < Duration::from_secs(1) {
            *t += 1e-3;
            last = dev.read_pose(*t);
            let c = dev.counts;
            if c.accepted + c.stale + c.malformed + c.refused >= n {
                break;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        last
    }

    #[test]
    fn packets_round_trip_and_bad_ones_are_named() {
        let p = PosePacket { flags: 1, seq: 7, client_time_us: 99, pose: pose(0.25) };
        assert_eq!(PosePacket::decode(&p.encode()), Ok(p));
        let f = ForcePacket {
            seq: 3,
            pose_seq: 7,
            client_time_us: 99,
            runtime_time_us: 5,
            force_n: [1.0, 2.0, 3.0],
            torque_n_m: [0.0; 3],
        };
        assert_eq!(ForcePacket::decode(&f.encode()), Some(f));
        assert!(PosePacket::decode(&[0u8; 10]).expect_err("short").contains("80-byte"));
        let mut b = p.encode();
        b[4] = 9;
        assert!(PosePacket::decode(&b).expect_err("version").contains("version 1"));
        let mut b = p.encode();
        b[24..32].copy_from_slice(&f64::NAN.to_le_bytes());
        assert!(PosePacket::decode(&b).expect_err("nan").contains("finite"));
        let mut b = p.encode();
        b[48..80].fill(0);
        assert!(PosePacket::decode(&b).expect_err("zero q").contains("quaternion"));
    }

    /// Lost, duplicated, reordered and malformed datagrams and a second client: the newest
    /// valid pose of the first client is used, the rest is counted and logged, and nothing
    /// blocks.
    #[test]
    fn the_bridge_survives_a_hostile_network() {
        let any: SocketAddr = "127.0.0.1:0".parse().expect("addr");
        let mut dev = UdpDevice::bind(any, DeviceLimits::default()).expect("bind");
        let to = dev.local_addr().expect("addr");
        let client = UdpSocket::bind(any).expect("client");
        let other = UdpSocket::bind(any).expect("other");
        let mut t = 0.0;
        assert_eq!(dev.read_pose(t), None, "no client yet, no pose, no block");
        send(&client, to, 1, 0.001);
        assert_eq!(read_until(&mut dev, 1, &mut t), Some(pose(0.001)));
        // 2 is lost; 4 arrives before 3; 4 again; garbage; the other client.
        send(&client, to, 4, 0.004);
        send(&client, to, 3, 0.003);
        send(&client, to, 4, 0.004);
        client.send_to(b"hello", to).expect("send");
        send(&other, to, 100, 0.1);
        let got = read_until(&mut dev, 6, &mut t);
        assert_eq!(got, Some(pose(0.004)), "the newest pose of the first client");
        let c = dev.counts;
        assert_eq!((c.accepted, c.stale, c.malformed, c.refused), (2, 2, 1, 1), "{c:?}");
        assert!(
            dev.log.iter().any(|l| l.contains("refused")) && dev.log.iter().any(|l| l.contains("80-byte")),
            "{:?}",
            dev.log
        );
        // Forces go to the client only.
        dev.write_force(t, [0.5, 0.0, 0.0], [0.0; 3]);
        let mut buf = [0u8; 128];
        client.set_read_timeout(Some(Duration::from_secs(1))).expect("timeout");
        let (len, _) = client.recv_from(&mut buf).expect("a force");
        let f = ForcePacket::decode(&buf[..len]).expect("force packet");
        assert_eq!((f.pose_seq, f.force_n), (4, [0.5, 0.0, 0.0]));
        // The first client leaves; the second is served.
        let leave = PosePacket { flags: 1, seq: 5, client_time_us: 5, pose: pose(0.005) };
        client.send_to(&leave.encode(), to).expect("send");
        read_until(&mut dev, 7, &mut t);
        assert_eq!(dev.client(), None);
        send(&other, to, 101, 0.101);
        assert_eq!(read_until(&mut dev, 8, &mut t), Some(pose(0.101)));
        assert_eq!(dev.client(), Some(other.local_addr().expect("addr")));
        // A flood is read a bounded number per tick.
        for _ in 0..3 * MAX_PACKETS_PER_TICK {
            other.send_to(b"x", to).expect("send");
        }
        std::thread::sleep(Duration::from_millis(50));
        let before = dev.counts.malformed;
        dev.read_pose(t + 1e-3);
        assert!(dev.counts.malformed - before <= MAX_PACKETS_PER_TICK as u64);
    }
}
