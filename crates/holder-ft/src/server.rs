//! The device side of RDT: what an ATI Net F/T does on its UDP port, for the simulator.
//!
//! The server answers one client at a time, the one that sent the last start request, and
//! streams to that client's address. The device decides the rate: it calls
//! [`RdtServer::send_record`] once per sample; the server only knows whether and to whom to send.

use std::io;
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};

use crate::rdt::{RdtCommand, RdtError, RdtRecord, RdtRequest};

/// A request received by the server, for the device to act on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ServerEvent {
    /// A client asked for streaming; the server now streams to it.
    StartStreaming {
        /// The client's address (records go there).
        client: SocketAddr,
        /// [`RdtCommand::Realtime`] or [`RdtCommand::Buffered`].
        command: RdtCommand,
        /// Records requested (0 = until stopped).
        sample_count: u32,
    },
    /// A client asked to stop streaming; the server stopped.
    Stop {
        /// Who asked.
        client: SocketAddr,
    },
    /// A client asked for a software bias; the device should tare its reading.
    Bias {
        /// Who asked.
        client: SocketAddr,
    },
    /// A datagram that is not a valid request (ignored, as a real sensor would).
    Malformed {
        /// Who sent it.
        from: SocketAddr,
        /// Why it was refused.
        error: RdtError,
    },
}

/// Where the server streams.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Stream {
    client: SocketAddr,
    /// Records still to send; `None` streams until stopped.
    remaining: Option<u32>,
}

/// A non-blocking RDT server on a UDP socket.
#[derive(Debug)]
pub struct RdtServer {
    socket: UdpSocket,
    stream: Option<Stream>,
    sent: u64,
}

impl RdtServer {
    /// Binds a non-blocking UDP socket (use port 0 for an ephemeral port in tests).
    pub fn bind(addr: impl ToSocketAddrs) -> io::Result<Self> {
        let socket = UdpSocket::bind(addr)?;
        socket.set_nonblocking(true)?;
        Ok(Self {
            socket,
            stream: None,
            sent: 0,
        })
    }

    /// The bound address.
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    /// Reads every pending request without blocking and applies it (start, stop); returns what
    /// was received, in order.
    pub fn poll(&mut self) -> io::Result<Vec<ServerEvent>> {
        let mut events = Vec::new();
        let mut buf = [0u8; 64];
        loop {
            match self.socket.recv_from(&mut buf) {
                Ok((len, from)) => events.push(self.handle(&buf[..len], from)),
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => return Ok(events),
                // A previous send to a closed port is reported here on Linux; it says nothing
                // about incoming requests.
                Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => continue,
                Err(e) => return Err(e),
            }
        }
    }

    fn handle(&mut self, datagram: &[u8], from: SocketAddr) -> ServerEvent {
        let request = match RdtRequest::parse(datagram) {
            Ok(r) => r,
            Err(error) => return ServerEvent::Malformed { from, error },
        };
        match request.command {
            RdtCommand::Realtime | RdtCommand::Buffered => {
                self.stream = Some(Stream {
                    client: from,
                    remaining: (request.sample_count != 0).then_some(request.sample_count),
                });
                ServerEvent::StartStreaming {
                    client: from,
                    command: request.command,
                    sample_count: request.sample_count,
                }
            }
            RdtCommand::Stop => {
                self.stream = None;
                ServerEvent::Stop { client: from }
            }
            RdtCommand::Bias => ServerEvent::Bias { client: from },
        }
    }

    /// Sends `record` to the streaming client; returns whether it was sent (false when not
    /// streaming). Counts down a finite sample count and stops when it is reached.
    pub fn send_record(&mut self, record: &RdtRecord) -> io::Result<bool> {
        self.send_raw(&record.encode())
    }

    /// Sends arbitrary bytes as if they were a record (for fault injection); same streaming
    /// rules as [`RdtServer::send_record`].
    pub fn send_raw(&mut self, bytes: &[u8]) -> io::Result<bool> {
        let Some(stream) = self.stream.as_mut() else {
            return Ok(false);
        };
        match self.socket.send_to(bytes, stream.client) {
            Ok(_) => {}
            // A client that went away must not stop the device; it will ask again.
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::ConnectionRefused | io::ErrorKind::WouldBlock
                ) =>
            {
                return Ok(false);
            }
            Err(e) => return Err(e),
        }
        self.sent += 1;
        if let Some(remaining) = stream.remaining.as_mut() {
            *remaining -= 1;
            if *remaining == 0 {
                self.stream = None;
            }
        }
        Ok(true)
    }

    /// Whether the server is streaming.
    pub fn is_streaming(&self) -> bool {
        self.stream.is_some()
    }

    /// The client being streamed to.
    pub fn client(&self) -> Option<SocketAddr> {
        self.stream.map(|s| s.client)
    }

    /// Records sent since the server was bound.
    pub fn records_sent(&self) -> u64 {
        self.sent
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, Instant};

    fn poll_until(server: &mut RdtServer, n: usize) -> Vec<ServerEvent> {
        let deadline = Instant::now() + Duration::from_secs(2);
        let mut events = Vec::new();
        while events.len() < n && Instant::now() < deadline {
            events.extend(server.poll().unwrap());
            std::thread::sleep(Duration::from_millis(1));
        }
        events
    }

    #[test]
    fn streams_a_finite_count_then_stops() {
        let mut server = RdtServer::bind("127.0.0.1:0").unwrap();
        let client = UdpSocket::bind("127.0.0.1:0").unwrap();
        client
            .set_read_timeout(Some(Duration::from_secs(2)))
            .unwrap();
        let addr = server.local_addr().unwrap();
        assert!(!server.send_record(&RdtRecord::default()).unwrap());

        // Hand-written request: real-time streaming of 2 samples.
        client
            .send_to(&[0x12, 0x34, 0x00, 0x02, 0x00, 0x00, 0x00, 0x02], addr)
            .unwrap();
        let events = poll_until(&mut server, 1);
        assert_eq!(
            events,
            vec![ServerEvent::StartStreaming {
                client: client.local_addr().unwrap(),
                command: RdtCommand::Realtime,
                sample_count: 2
            }]
        );
        let record = RdtRecord {
            rdt_sequence: 1,
            counts: [1, 2, 3, 4, 5, 6],
            ..RdtRecord::default()
        };
        assert!(server.send_record(&record).unwrap());
        assert!(server.send_record(&record).unwrap());
        assert!(!server.send_record(&record).unwrap());
        assert!(!server.is_streaming());
        let mut buf = [0u8; 64];
        let (len, from) = client.recv_from(&mut buf).unwrap();
        assert_eq!((len, from), (36, addr));
        assert_eq!(&buf[..4], &[0, 0, 0, 1]);
        assert_eq!(&buf[32..36], &[0, 0, 0, 6]);
        assert_eq!(server.records_sent(), 2);
    }

    #[test]
    fn stop_bias_and_malformed_requests_are_reported() {
        let mut server = RdtServer::bind("127.0.0.1:0").unwrap();
        let client = UdpSocket::bind("127.0.0.1:0").unwrap();
        let me = client.local_addr().unwrap();
        let addr = server.local_addr().unwrap();
        client
            .send_to(&RdtRequest::start_realtime(0).encode(), addr)
            .unwrap();
        client
            .send_to(&[0x12, 0x34, 0x00, 0x42, 0, 0, 0, 0], addr)
            .unwrap();
        client.send_to(&[0x12, 0x34, 0x00], addr).unwrap();
        client
            .send_to(&[0x12, 0x34, 0x00, 0x00, 0, 0, 0, 0], addr)
            .unwrap();
        let events = poll_until(&mut server, 4);
        assert_eq!(
            events,
            vec![
                ServerEvent::StartStreaming {
                    client: me,
                    command: RdtCommand::Realtime,
                    sample_count: 0
                },
                ServerEvent::Bias { client: me },
                ServerEvent::Malformed {
                    from: me,
                    error: RdtError::RequestLength { len: 3 }
                },
                ServerEvent::Stop { client: me },
            ]
        );
        assert!(!server.is_streaming());
    }
}
