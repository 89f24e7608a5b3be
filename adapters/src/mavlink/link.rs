//! The byte transport under the codec, addressed with the `mavlink` crate's
//! connection strings:
//!
//! | string | does |
//! | --- | --- |
//! | `udpin:HOST:PORT` | binds `HOST:PORT`, answers whoever sent last (a vehicle's or simulator's side) |
//! | `udpout:HOST:PORT` | sends to `HOST:PORT` from an ephemeral port (a companion's side, e.g. PX4 SITL's 14540) |
//! | `serial:PATH:BAUD` | a serial port (e.g. `/dev/ttyAMA0:921600` to the flight controller's TELEM2) |

use super::codec::{Frame, FrameError, FrameScanner};
use std::io::{self, Read, Write};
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

impl std::str::FromStr for Endpoint {
    type Err = EndpointError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let addr = |a: &str| {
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

enum Port {
    Udp {
        socket: UdpSocket,
        peer: Option<SocketAddr>,
        /// `udpin`: the peer follows the last sender.
        follow: bool,
    },
    Serial(Box<dyn serialport::SerialPort>),
}

/// An open link: bytes out, frames in.
pub struct Link {
    port: Port,
    scanner: FrameScanner,
    buf: Vec<u8>,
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
            Endpoint::Serial { path, baud } => Port::Serial(
                serialport::new(path, *baud)
                    .timeout(Duration::from_millis(1))
                    .open()
                    .map_err(io::Error::other)?,
            ),
        };
        Ok(Self {
            port,
            scanner: FrameScanner::new(),
            buf: vec![0; 4096],
        })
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
                            if *follow {
                                *peer = Some(from);
                            }
                            errors.extend(self.scanner.push_datagram(&self.buf[..n], frames));
                            return self.drain(frames, errors);
                        }
                        Err(e) if is_timeout(&e) => std::thread::sleep(wait.min(POLL_SLICE)),
                        // A `udpout` peer that is not (yet) listening.
                        Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => {}
                        Err(e) => return Err(e),
                    }
                }
                Port::Serial(s) => {
                    s.set_timeout(wait.min(Duration::from_millis(5)))
                        .map_err(io::Error::other)?;
                    match s.read(&mut self.buf) {
                        Ok(n) => {
                            self.scanner.push(&self.buf[..n]);
                            while let Some(r) = self.scanner.next_frame() {
                                match r {
                                    Ok(f) => frames.push(f),
                                    Err(e) => errors.push(e),
                                }
                            }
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

    /// Whatever is already waiting, without blocking.
    fn drain(&mut self, frames: &mut Vec<Frame>, errors: &mut Vec<FrameError>) -> io::Result<()> {
        if let Port::Udp {
            socket,
            peer,
            follow,
        } = &mut self.port
        {
            loop {
                match socket.recv_from(&mut self.buf) {
                    Ok((n, from)) => {
                        if *follow {
                            *peer = Some(from);
                        }
                        errors.extend(self.scanner.push_datagram(&self.buf[..n], frames));
                    }
                    Err(e) if is_timeout(&e) => return Ok(()),
                    Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => return Ok(()),
                    Err(e) => return Err(e),
                }
            }
        } else {
            Ok(())
        }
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
}
