//! The byte transport under the codec, addressed with the `mavlink` crate's
//! connection strings:
//!
//! | string | does |
//! | --- | --- |
//! | `udpin:HOST:PORT` | binds `HOST:PORT`, answers whoever sent the last frame it accepted (a vehicle's or simulator's side; junk, foreign or badly signed datagrams do not redirect it) |
//! | `udpin:PORT` | binds `127.0.0.1:PORT`: loopback only unless an address is given (`udpin:0.0.0.0:14540` listens on every interface) |
//! | `udpout:HOST:PORT` | sends to `HOST:PORT` from an ephemeral port (a companion's side, e.g. PX4 SITL's 14540) |
//! | `udpout:PORT` | sends to `127.0.0.1:PORT` |
//! | `serial:PATH:BAUD` | a serial port (e.g. `/dev/ttyAMA0:921600` to the flight controller's TELEM2) |
//!
//! The receive path is bounded: one receive call reads at most
//! [`MAX_DATAGRAMS_PER_CALL`] datagrams (the rest wait in the kernel's
//! socket buffer, whose size the kernel bounds and which drops what does
//! not fit), delivers at most [`super::codec::MAX_FRAMES_PER_CALL`] frames
//! and keeps at most [`MAX_ERRORS_PER_CALL`] errors; everything beyond is
//! counted. A flood therefore neither grows memory nor holds the caller
//! past its deadline by more than one call's worth of work.
//!
//! With [`Link::set_signing`] every frame sent is signed
//! ([`super::signing::Signer`]) and every frame received is checked
//! ([`super::signing::Verifier`]); [`Link::set_source_filter`] keeps only
//! one system and component.

use super::codec::{Frame, FrameError, FrameScanner};
use super::signing::{Signer, SigningConfig, Verifier};
use ::mavlink::dialects::common::MavMessage;
use ::mavlink::{MAVLinkV2MessageRaw, MavHeader};
use std::io;
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::time::{Duration, Instant};

/// A parsed connection string.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Endpoint {
    /// `udpin:`: listen here.
    UdpIn(SocketAddr),
    /// `udpout:`: send there.
    UdpOut(SocketAddr),
    /// `serial:`: this device at this baud rate.
    Serial {
        /// Device path.
        path: String,
        /// Baud rate.
        baud: u32,
    },
}

/// A connection string that does not parse.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum EndpointError {
    /// Not `udpin:`, `udpout:` or `serial:`.
    #[error(
        "connection string '{0}' is not udpin:HOST:PORT, udpout:HOST:PORT or serial:PATH:BAUD"
    )]
    Scheme(String),
    /// The address does not resolve.
    #[error("address '{0}' does not resolve to HOST:PORT")]
    Address(String),
    /// The baud rate is not a positive integer.
    #[error("baud rate '{0}' is not a positive integer")]
    Baud(String),
}

/// The host a `udpin:PORT` or `udpout:PORT` without one means: loopback.
pub const DEFAULT_HOST: &str = "127.0.0.1";

impl std::str::FromStr for Endpoint {
    type Err = EndpointError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let addr = |a: &str| {
            // `PORT` or `:PORT` alone: loopback.
            let port = a.strip_prefix(':').unwrap_or(a);
            if !port.is_empty() && port.bytes().all(|c| c.is_ascii_digit()) {
                if let Ok(p) = port.parse::<u16>() {
                    return Ok(SocketAddr::from(([127, 0, 0, 1], p)));
                }
            }
            a.to_socket_addrs()
                .ok()
                .and_then(|mut it| it.next())
                .ok_or_else(|| EndpointError::Address(a.to_string()))
        };
        if let Some(a) = s.strip_prefix("udpin:") {
            Ok(Endpoint::UdpIn(addr(a)?))
        } else if let Some(a) = s.strip_prefix("udpout:") {
            Ok(Endpoint::UdpOut(addr(a)?))
        } else if let Some(rest) = s.strip_prefix("serial:") {
            let (path, baud) = rest
                .rsplit_once(':')
                .ok_or_else(|| EndpointError::Baud(String::new()))?;
            let baud: u32 = baud
                .parse()
                .ok()
                .filter(|b| *b > 0)
                .ok_or_else(|| EndpointError::Baud(baud.to_string()))?;
            if path.is_empty() {
                return Err(EndpointError::Scheme(s.to_string()));
            }
            Ok(Endpoint::Serial {
                path: path.to_string(),
                baud,
            })
        } else {
            Err(EndpointError::Scheme(s.to_string()))
        }
    }
}

/// Longest sleep between two looks at a UDP socket: the latency a datagram
/// may wait before it is read.
const POLL_SLICE: Duration = Duration::from_micros(500);

/// Most datagrams one receive call reads (module doc).
pub const MAX_DATAGRAMS_PER_CALL: usize = 64;

/// Most errors one receive call reports; the rest are counted only.
pub const MAX_ERRORS_PER_CALL: usize = 64;

enum Port {
    Udp {
        socket: UdpSocket,
        peer: Option<SocketAddr>,
        /// `udpin`: the peer follows the last sender.
        follow: bool,
    },
    Serial(serial2::SerialPort),
}

/// An open link: bytes out, frames in.
pub struct Link {
    port: Port,
    scanner: FrameScanner,
    buf: Vec<u8>,
    signer: Option<Signer>,
    /// The frame being sent, serialised (and signed) in place.
    tx: MAVLinkV2MessageRaw,
}

impl std::fmt::Debug for Link {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Link")
            .field("counters", &self.scanner.counters())
            .finish_non_exhaustive()
    }
}

impl Link {
    /// Opens `endpoint`.
    pub fn open(endpoint: &Endpoint) -> io::Result<Self> {
        let udp = |a: SocketAddr| {
            let s = UdpSocket::bind(a)?;
            s.set_nonblocking(true)?;
            Ok::<_, io::Error>(s)
        };
        let port = match endpoint {
            Endpoint::UdpIn(a) => Port::Udp {
                socket: udp(*a)?,
                peer: None,
                follow: true,
            },
            Endpoint::UdpOut(a) => {
                let any: SocketAddr = if a.is_ipv4() {
                    "0.0.0.0:0".parse().expect("literal address")
                } else {
                    "[::]:0".parse().expect("literal address")
                };
                Port::Udp {
                    socket: udp(any)?,
                    peer: Some(*a),
                    follow: false,
                }
            }
            Endpoint::Serial { path, baud } => {
                // Raw, 8 data bits, no parity, one stop bit, no flow control.
                let mut s = serial2::SerialPort::open(path, *baud)?;
                s.set_read_timeout(Duration::from_millis(1))?;
                s.set_write_timeout(Duration::from_millis(1))?;
                Port::Serial(s)
            }
        };
        Ok(Self {
            port,
            scanner: FrameScanner::new(),
            buf: vec![0; 4096],
            signer: None,
            tx: MAVLinkV2MessageRaw::new(),
        })
    }

    /// Signs every frame sent with [`Self::send_message`] and checks every
    /// frame received (module [`super::signing`]).
    pub fn set_signing(&mut self, config: &SigningConfig) {
        self.signer = Some(Signer::new(config.key.clone(), config.link_id));
        self.scanner.policy_mut().verifier =
            Some(Verifier::new(config.key.clone(), config.allow_unsigned));
    }

    /// Keeps only frames from `source` (system id, component id); `None`:
    /// any. Frames dropped are counted as foreign.
    pub fn set_source_filter(&mut self, source: Option<(u8, u8)>) {
        self.scanner.policy_mut().source = source;
    }

    /// Whether frames sent are signed.
    pub fn signing(&self) -> bool {
        self.signer.is_some()
    }

    /// Serialises `message` as one MAVLink 2 frame (signed with a key),
    /// without allocating, and sends it as [`Self::send`] does; the bytes
    /// are [`Self::last_sent`] afterwards.
    pub fn send_message(&mut self, header: MavHeader, message: &MavMessage) -> io::Result<bool> {
        match &mut self.signer {
            Some(signer) => {
                self.tx.serialize_message_for_signing(header, message);
                signer.sign(&mut self.tx);
            }
            None => self.tx.serialize_message(header, message),
        }
        let mut tx = std::mem::take(&mut self.tx);
        let r = self.send(tx.raw_bytes());
        std::mem::swap(&mut tx, &mut self.tx);
        r
    }

    /// The bytes of the last frame [`Self::send_message`] serialised.
    pub fn last_sent(&self) -> &[u8] {
        self.tx.raw_bytes()
    }

    /// The local address of a UDP link.
    pub fn local_addr(&self) -> Option<SocketAddr> {
        match &self.port {
            Port::Udp { socket, .. } => socket.local_addr().ok(),
            Port::Serial(_) => None,
        }
    }

    /// What the frame scanner counted.
    pub fn counters(&self) -> super::codec::LinkCounters {
        self.scanner.counters()
    }

    /// Sends one frame; `Ok(false)` when it was not sent: a `udpin` link
    /// that has heard no one yet, or a full UDP send buffer.
    pub fn send(&mut self, frame: &[u8]) -> io::Result<bool> {
        match &mut self.port {
            Port::Udp { socket, peer, .. } => match peer {
                // A full send buffer drops the datagram, as the network may.
                Some(p) => match socket.send_to(frame, *p) {
                    Ok(_) => Ok(true),
                    Err(e) if e.kind() == io::ErrorKind::WouldBlock => Ok(false),
                    Err(e) => Err(e),
                },
                None => Ok(false),
            },
            Port::Serial(s) => s.write_all(frame).map(|()| true),
        }
    }

    /// Waits until data arrives or `deadline` passes, then takes whatever
    /// is waiting without blocking: frames go to `frames`, the reasons of
    /// refused bytes to `errors`.
    pub fn recv_until(
        &mut self,
        deadline: Instant,
        frames: &mut Vec<Frame>,
        errors: &mut Vec<FrameError>,
    ) -> io::Result<()> {
        loop {
            let now = Instant::now();
            let Some(wait) = deadline
                .checked_duration_since(now)
                .filter(|d| !d.is_zero())
            else {
                return self.drain(frames, errors);
            };
            match &mut self.port {
                Port::Udp {
                    socket,
                    peer,
                    follow,
                } => {
                    // The socket is non-blocking: a socket timeout would be
                    // rounded to the kernel's tick (4-10 ms), a sleep is not.
                    match socket.recv_from(&mut self.buf) {
                        Ok((n, from)) => {
                            let datagram = &self.buf[..n];
                            take_datagram(
                                &mut self.scanner,
                                datagram,
                                from,
                                peer,
                                *follow,
                                frames,
                                errors,
                            );
                            return self.drain(frames, errors);
                        }
                        Err(e) if is_timeout(&e) => std::thread::sleep(wait.min(POLL_SLICE)),
                        // A `udpout` peer that is not (yet) listening.
                        Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => {}
                        Err(e) => return Err(e),
                    }
                }
                Port::Serial(s) => {
                    s.set_read_timeout(wait.min(Duration::from_millis(5)))?;
                    match s.read(&mut self.buf) {
                        Ok(n) => {
                            self.scanner.push(&self.buf[..n]);
                            self.scanner.scan_into(frames, errors, MAX_ERRORS_PER_CALL);
                            if n > 0 {
                                return Ok(());
                            }
                        }
                        Err(e) if is_timeout(&e) => {}
                        Err(e) => return Err(e),
                    }
                }
            }
        }
    }

    /// Whatever is already waiting, without blocking, up to
    /// [`MAX_DATAGRAMS_PER_CALL`] datagrams in all.
    fn drain(&mut self, frames: &mut Vec<Frame>, errors: &mut Vec<FrameError>) -> io::Result<()> {
        if let Port::Udp {
            socket,
            peer,
            follow,
        } = &mut self.port
        {
            // One datagram was read by the caller.
            for _ in 1..MAX_DATAGRAMS_PER_CALL {
                match socket.recv_from(&mut self.buf) {
                    Ok((n, from)) => {
                        let datagram = &self.buf[..n];
                        take_datagram(
                            &mut self.scanner,
                            datagram,
                            from,
                            peer,
                            *follow,
                            frames,
                            errors,
                        );
                    }
                    Err(e) if is_timeout(&e) => return Ok(()),
                    Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => return Ok(()),
                    Err(e) => return Err(e),
                }
            }
            Ok(())
        } else {
            Ok(())
        }
    }
}

/// Scans one datagram received from `from`; a link that follows its peer
/// (`udpin`) answers `from` from then on if the datagram held a frame it
/// accepted.
fn take_datagram(
    scanner: &mut FrameScanner,
    datagram: &[u8],
    from: std::net::SocketAddr,
    peer: &mut Option<std::net::SocketAddr>,
    follow: bool,
    frames: &mut Vec<Frame>,
    errors: &mut Vec<FrameError>,
) {
    let before = frames.len();
    scanner.scan_datagram(datagram, frames, errors, MAX_ERRORS_PER_CALL);
    if follow && frames.len() > before {
        *peer = Some(from);
    }
}

fn is_timeout(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut | io::ErrorKind::Interrupted
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_mavlink_crate_strings() {
        assert_eq!(
            "udpin:127.0.0.1:14540".parse(),
            Ok(Endpoint::UdpIn("127.0.0.1:14540".parse().unwrap()))
        );
        assert_eq!(
            "udpout:127.0.0.1:14580".parse(),
            Ok(Endpoint::UdpOut("127.0.0.1:14580".parse().unwrap()))
        );
        assert_eq!(
            "serial:/dev/ttyACM0:921600".parse(),
            Ok(Endpoint::Serial {
                path: "/dev/ttyACM0".into(),
                baud: 921600
            })
        );
        assert_eq!(
            "serial:/dev/ttyACM0:fast".parse::<Endpoint>(),
            Err(EndpointError::Baud("fast".into()))
        );
        assert_eq!(
            "tcp:1.2.3.4:5".parse::<Endpoint>(),
            Err(EndpointError::Scheme("tcp:1.2.3.4:5".into()))
        );
        assert!(matches!(
            "udpin:nohost".parse::<Endpoint>(),
            Err(EndpointError::Address(_))
        ));
    }

    #[test]
    fn a_udp_endpoint_without_an_address_is_loopback_only() {
        let lo = |p: u16| SocketAddr::from(([127, 0, 0, 1], p));
        assert_eq!("udpin:14540".parse(), Ok(Endpoint::UdpIn(lo(14540))));
        assert_eq!("udpin::14540".parse(), Ok(Endpoint::UdpIn(lo(14540))));
        assert_eq!("udpout:14580".parse(), Ok(Endpoint::UdpOut(lo(14580))));
        // Every interface only when asked for.
        assert_eq!(
            "udpin:0.0.0.0:14540".parse(),
            Ok(Endpoint::UdpIn("0.0.0.0:14540".parse().unwrap()))
        );
        assert!(matches!(
            "udpin:70000".parse::<Endpoint>(),
            Err(EndpointError::Address(_))
        ));
        let link = Link::open(&"udpin:0".parse().unwrap()).unwrap();
        assert!(link.local_addr().unwrap().ip().is_loopback());
    }

    /// A flood of foreign frames and junk through a real socket: each
    /// receive call stays within its caps, every frame is counted, and the
    /// configured source's frames still come through.
    #[test]
    fn a_flood_is_read_in_bounded_calls_and_counted() {
        use crate::mavlink::codec::{encode, MAX_FRAMES_PER_CALL};
        use ::mavlink::dialects::common::HEARTBEAT_DATA;
        let mut link = Link::open(&"udpin:0".parse().unwrap()).unwrap();
        link.set_source_filter(Some((1, 1)));
        let to = link.local_addr().unwrap();
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        let from = |system_id| MavHeader {
            system_id,
            component_id: 1,
            sequence: 0,
        };
        let foreign = encode(from(42), &hb);
        let ours = encode(from(1), &hb);
        // 40 foreign frames in one datagram, then junk, then one of ours.
        let burst: Vec<u8> = foreign
            .iter()
            .copied()
            .cycle()
            .take(40 * foreign.len())
            .collect();
        let junk = [0x55u8; 300];
        let (mut sent_foreign, mut sent_junk) = (0u64, 0u64);
        for _ in 0..50 {
            tx.send_to(&burst, to).unwrap();
            tx.send_to(&junk, to).unwrap();
            sent_foreign += 40;
            sent_junk += junk.len() as u64;
        }
        tx.send_to(&ours, to).unwrap();
        let (mut frames, mut errors) = (Vec::new(), Vec::new());
        let mut calls = 0;
        let mut got = 0;
        let end = Instant::now() + Duration::from_secs(5);
        while Instant::now() < end && got == 0 {
            frames.clear();
            errors.clear();
            link.recv_until(
                Instant::now() + Duration::from_millis(5),
                &mut frames,
                &mut errors,
            )
            .unwrap();
            assert!(frames.len() <= MAX_FRAMES_PER_CALL);
            assert!(errors.len() <= MAX_ERRORS_PER_CALL);
            got += frames.len();
            calls += 1;
        }
        assert_eq!(got, 1, "our frame came through");
        // 101 datagrams at most 64 a call.
        assert!(calls >= 2, "{calls} calls");
        let c = link.counters();
        assert_eq!(c.foreign, sent_foreign);
        assert_eq!(c.bytes_skipped, sent_junk);
        assert_eq!(c.frames, 1);
    }

    /// A serial link over a pseudo-terminal: a frame sent comes out of the
    /// other end byte for byte, and a frame written into it is received.
    #[test]
    fn a_serial_link_carries_frames_both_ways() {
        use crate::mavlink::codec::encode;
        use ::mavlink::dialects::common::HEARTBEAT_DATA;
        use nix::fcntl::OFlag;
        use nix::pty::{grantpt, posix_openpt, ptsname_r, unlockpt};
        use std::io::{Read, Write};
        let master = posix_openpt(OFlag::O_RDWR | OFlag::O_NOCTTY).unwrap();
        grantpt(&master).unwrap();
        unlockpt(&master).unwrap();
        let path = ptsname_r(&master).unwrap();
        let mut link = Link::open(&Endpoint::Serial {
            path,
            baud: 921_600,
        })
        .unwrap();
        assert_eq!(link.local_addr(), None);
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        let header = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 7,
        };
        assert!(link.send_message(header, &hb).unwrap());
        let sent = link.last_sent().to_vec();
        let mut master = std::fs::File::from(std::os::fd::OwnedFd::from(master));
        let mut out = vec![0u8; sent.len()];
        master.read_exact(&mut out).unwrap();
        assert_eq!(out, sent);
        master.write_all(&encode(header, &hb)).unwrap();
        let (mut frames, mut errors) = (Vec::new(), Vec::new());
        let end = Instant::now() + Duration::from_secs(5);
        while Instant::now() < end && frames.is_empty() {
            link.recv_until(
                Instant::now() + Duration::from_millis(20),
                &mut frames,
                &mut errors,
            )
            .unwrap();
        }
        assert!(errors.is_empty(), "{errors:?}");
        assert_eq!(frames.len(), 1);
        assert_eq!(frames[0].header.sequence, 7);
        assert_eq!(frames[0].message, hb);
    }
}
