//! UDP receive with the kernel's arrival time of each datagram.
//!
//! A 1 kHz loop judged by when its process got around to reading a datagram charges the
//! reader's own scheduling delay to the sender. The kernel stamps each datagram when it
//! arrives (SO_TIMESTAMPNS, CLOCK_REALTIME); [`recv_stamped`] returns that stamp on
//! CLOCK_MONOTONIC, the clock every teleimp sample uses.

use std::net::{SocketAddr, SocketAddrV4, SocketAddrV6, UdpSocket};
use std::os::fd::AsRawFd;

use ipc_types::monotonic_ns;
pub use teleimp_config::Peer;

/// Asks the kernel to stamp every datagram received on `socket`.
pub fn enable_rx_timestamps(socket: &UdpSocket) -> std::io::Result<()> {
    let on: libc::c_int = 1;
    // SAFETY: setsockopt with an int option value we own, on a descriptor we borrow.
    let rc = unsafe {
        libc::setsockopt(
            socket.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_TIMESTAMPNS,
            (&on as *const libc::c_int).cast(),
            core::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// One received datagram.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Received {
    pub len: usize,
    pub from: SocketAddr,
    /// Arrival in the kernel on CLOCK_MONOTONIC, ns; the time of the read if the kernel
    /// gave no stamp (timestamps not enabled).
    pub kernel_ns: u64,
    /// When the read returned, CLOCK_MONOTONIC ns.
    pub read_ns: u64,
}

fn realtime_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_REALTIME, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Receives one datagram into `buf`. `nonblocking`: return WouldBlock instead of waiting
/// (for draining a socket; a blocking socket with a read timeout still times out).
pub fn recv_stamped(
    socket: &UdpSocket,
    buf: &mut [u8],
    nonblocking: bool,
) -> std::io::Result<Received> {
    // SAFETY: zeroed sockaddr_storage and a cmsg buffer are valid initial values.
    let mut addr: libc::sockaddr_storage = unsafe { core::mem::zeroed() };
    let mut control = [0u64; 8];
    let mut iov = libc::iovec {
        iov_base: buf.as_mut_ptr().cast(),
        iov_len: buf.len(),
    };
    // SAFETY: msghdr is plain data; every pointer set below outlives the call.
    let mut msg: libc::msghdr = unsafe { core::mem::zeroed() };
    msg.msg_name = (&mut addr as *mut libc::sockaddr_storage).cast();
    msg.msg_namelen = core::mem::size_of::<libc::sockaddr_storage>() as libc::socklen_t;
    msg.msg_iov = &mut iov;
    msg.msg_iovlen = 1;
    msg.msg_control = control.as_mut_ptr().cast();
    msg.msg_controllen = core::mem::size_of_val(&control);
    let flags = if nonblocking { libc::MSG_DONTWAIT } else { 0 };
    // SAFETY: recvmsg on a descriptor we borrow, into buffers described by msg.
    let n = unsafe { libc::recvmsg(socket.as_raw_fd(), &mut msg, flags) };
    if n < 0 {
        return Err(std::io::Error::last_os_error());
    }
    let read_ns = monotonic_ns();
    let mut kernel_ns = read_ns;
    // SAFETY: the CMSG macros walk the control buffer the kernel filled, within
    // msg_controllen.
    unsafe {
        let mut c = libc::CMSG_FIRSTHDR(&msg);
        while !c.is_null() {
            if (*c).cmsg_level == libc::SOL_SOCKET && (*c).cmsg_type == libc::SCM_TIMESTAMPNS {
                let ts = core::ptr::read_unaligned(libc::CMSG_DATA(c).cast::<libc::timespec>());
                let stamp = ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64;
                // The stamp is on CLOCK_REALTIME: move it by how far the datagram is in
                // the past (the two clocks are read within a microsecond of each other).
                let age = realtime_ns().saturating_sub(stamp);
                kernel_ns = monotonic_ns().saturating_sub(age).min(read_ns);
            }
            c = libc::CMSG_NXTHDR(&msg, c);
        }
    }
    let from = sockaddr(&addr).ok_or_else(|| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            "datagram from an address that is neither IPv4 nor IPv6",
        )
    })?;
    Ok(Received {
        len: n as usize,
        from,
        kernel_ns,
        read_ns,
    })
}

/// The next datagram already waiting on `socket`, without waiting: None once it is drained.
/// A transient error that is not "nothing waiting" (EINTR, or a pending ICMP refusal of an
/// earlier send) is passed over and the socket read again.
pub fn next_pending(socket: &UdpSocket, buf: &mut [u8]) -> std::io::Result<Option<Received>> {
    loop {
        match recv_stamped(socket, buf, true) {
            Ok(r) => return Ok(Some(r)),
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return Ok(None),
            Err(e) if crate::is_transient(&e) => continue,
            Err(e) => return Err(e),
        }
    }
}

/// A receiving UDP socket that wakes its process: blocking with a read timeout (so the
/// process still sends its heartbeat and sees a shutdown request), every datagram stamped,
/// the newest good one of a pile taken, the refused ones counted and reported at most once a
/// second. With a [`Peer`] ([`Endpoint::only_from`]) a datagram from anyone else is
/// counted as foreign and dropped unread: never decoded, never answered.
#[derive(Debug)]
pub struct Endpoint {
    socket: UdpSocket,
    buf: Vec<u8>,
    peer: Option<Peer>,
    /// Datagrams from another sender than the peer, so far.
    pub foreign: u64,
    /// Datagrams the decoder refused, so far.
    pub refused: u64,
    /// Good datagrams passed over for a newer one queued behind them, so far.
    pub replaced: u64,
    refusals: crate::log_limit::LogLimit,
}

impl Endpoint {
    /// Binds `addr`; a wait returns after `timeout` at most.
    pub fn bind(addr: SocketAddr, timeout: std::time::Duration) -> std::io::Result<Self> {
        let socket = UdpSocket::bind(addr)?;
        enable_rx_timestamps(&socket)?;
        socket.set_read_timeout(Some(timeout))?;
        Ok(Self {
            socket,
            buf: vec![0; 2048],
            peer: None,
            foreign: 0,
            refused: 0,
            replaced: 0,
            refusals: crate::log_limit::LogLimit::new(1),
        })
    }

    /// Takes datagrams from `peer` only.
    pub fn only_from(mut self, peer: Peer) -> Self {
        self.peer = Some(peer);
        self
    }

    pub fn socket(&self) -> &UdpSocket {
        &self.socket
    }

    /// Waits for a datagram (at most the timeout: then None) and returns the newest that
    /// `decode` accepts of it and of those already queued behind it: after a stall a 1 kHz
    /// receiver answers only the newest. A refused datagram is counted, and at most one line
    /// a second on stderr (prefixed with `name`) says where from and why.
    pub fn wait_newest<T, E: std::fmt::Display>(
        &mut self,
        name: &str,
        mut decode: impl FnMut(&[u8]) -> Result<T, E>,
    ) -> std::io::Result<Option<(T, Received)>> {
        let mut next = match recv_stamped(&self.socket, &mut self.buf, false) {
            Ok(r) => Some(r),
            Err(e) if crate::is_transient(&e) => return Ok(None),
            Err(e) => return Err(e),
        };
        let mut newest = None;
        while let Some(r) = next {
            if let Some(peer) = self.peer.filter(|p| !p.accepts(r.from)) {
                self.foreign += 1;
                if self.refusals.allow(r.read_ns).is_some() {
                    eprintln!(
                        "{name}: ignored a datagram from {}, not the configured peer {peer} \
                         ({} foreign so far)",
                        r.from, self.foreign
                    );
                }
                next = next_pending(&self.socket, &mut self.buf)?;
                continue;
            }
            match decode(&self.buf[..r.len]) {
                Ok(v) => {
                    self.replaced += newest.is_some() as u64;
                    newest = Some((v, r));
                }
                Err(e) => {
                    self.refused += 1;
                    if self.refusals.allow(r.read_ns).is_some() {
                        eprintln!(
                            "{name}: ignored datagram from {}: {e} ({} ignored so far)",
                            r.from, self.refused
                        );
                    }
                }
            }
            next = next_pending(&self.socket, &mut self.buf)?;
        }
        Ok(newest)
    }
}

fn sockaddr(addr: &libc::sockaddr_storage) -> Option<SocketAddr> {
    match addr.ss_family as libc::c_int {
        libc::AF_INET => {
            // SAFETY: the family says the storage holds a sockaddr_in.
            let a =
                unsafe { &*(addr as *const libc::sockaddr_storage).cast::<libc::sockaddr_in>() };
            Some(SocketAddr::V4(SocketAddrV4::new(
                u32::from_be(a.sin_addr.s_addr).into(),
                u16::from_be(a.sin_port),
            )))
        }
        libc::AF_INET6 => {
            // SAFETY: the family says the storage holds a sockaddr_in6.
            let a =
                unsafe { &*(addr as *const libc::sockaddr_storage).cast::<libc::sockaddr_in6>() };
            Some(SocketAddr::V6(SocketAddrV6::new(
                a.sin6_addr.s6_addr.into(),
                u16::from_be(a.sin6_port),
                a.sin6_flowinfo,
                a.sin6_scope_id,
            )))
        }
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_newest_good_datagram_of_a_pile_is_taken_the_others_counted() {
        let mut rx = Endpoint::bind(
            "127.0.0.1:0".parse().unwrap(),
            std::time::Duration::from_millis(20),
        )
        .unwrap();
        let to = rx.socket().local_addr().unwrap();
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        for d in [&b"1"[..], b"x", b"2", b"3", b"y"] {
            tx.send_to(d, to).unwrap();
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
        let digit = |b: &[u8]| match b {
            [c @ b'0'..=b'9'] => Ok(c - b'0'),
            _ => Err(format!("{b:?} is not a digit")),
        };
        let (v, r) = rx.wait_newest("test", digit).unwrap().unwrap();
        assert_eq!((v, r.len, r.from), (3, 1, tx.local_addr().unwrap()));
        assert_eq!((rx.replaced, rx.refused), (2, 2));
        // Nothing more: the wait times out.
        assert!(rx.wait_newest("test", digit).unwrap().is_none());
    }

    #[test]
    fn a_datagram_from_anyone_but_the_peer_is_counted_and_never_decoded() {
        let robot = UdpSocket::bind("127.0.0.1:0").unwrap();
        let stranger = UdpSocket::bind("127.0.0.2:0").unwrap();
        let mut rx = Endpoint::bind(
            "127.0.0.1:0".parse().unwrap(),
            std::time::Duration::from_millis(20),
        )
        .unwrap()
        .only_from(Peer::from(robot.local_addr().unwrap()));
        let to = rx.socket().local_addr().unwrap();
        stranger.send_to(b"7", to).unwrap();
        robot.send_to(b"1", to).unwrap();
        stranger.send_to(b"8", to).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(20));
        let decoded = std::cell::RefCell::new(Vec::new());
        let digit = |b: &[u8]| {
            decoded.borrow_mut().push(b[0]);
            Ok::<_, String>(b[0] - b'0')
        };
        let (v, r) = rx.wait_newest("test", digit).unwrap().unwrap();
        assert_eq!((v, r.from), (1, robot.local_addr().unwrap()));
        assert_eq!(*decoded.borrow(), b"1");
        assert_eq!((rx.foreign, rx.refused, rx.replaced), (2, 0, 0));
        // Only foreign datagrams: nothing is returned, nothing decoded.
        stranger.send_to(b"9", to).unwrap();
        assert!(rx.wait_newest("test", digit).unwrap().is_none());
        assert_eq!((rx.foreign, decoded.borrow().len()), (3, 1));
    }

    #[test]
    fn the_kernel_stamp_is_the_arrival_not_the_read() {
        let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        enable_rx_timestamps(&rx).unwrap();
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        // The kernel switches receive timestamping on for the system asynchronously (a
        // deferred static key) when the first socket asks: until then a datagram is
        // stamped when it is read. One datagram through first, so the measured one is not.
        tx.send_to(b"warm", rx.local_addr().unwrap()).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(20));
        let mut warm = [0u8; 16];
        recv_stamped(&rx, &mut warm, true).unwrap();
        let before = monotonic_ns();
        tx.send_to(b"hello", rx.local_addr().unwrap()).unwrap();
        let sent = monotonic_ns();
        std::thread::sleep(std::time::Duration::from_millis(20));
        let mut buf = [0u8; 16];
        let r = recv_stamped(&rx, &mut buf, true).unwrap();
        assert_eq!(&buf[..r.len], b"hello");
        assert_eq!(r.from, tx.local_addr().unwrap());
        // Arrived while it was sent (give the clock conversion 1 ms), read 20 ms later.
        assert!(r.kernel_ns + 1_000_000 >= before, "{r:?} {before}");
        assert!(r.kernel_ns <= sent + 1_000_000, "{r:?} {sent}");
        assert!(r.read_ns >= sent + 19_000_000, "{r:?}");
        let e = recv_stamped(&rx, &mut buf, true).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::WouldBlock);
    }

    #[test]
    fn ipv6_senders_are_named() {
        let rx = UdpSocket::bind("[::1]:0").unwrap();
        let tx = UdpSocket::bind("[::1]:0").unwrap();
        tx.send_to(b"x", rx.local_addr().unwrap()).unwrap();
        let mut buf = [0u8; 4];
        let r = recv_stamped(&rx, &mut buf, false).unwrap();
        assert_eq!(r.from, tx.local_addr().unwrap());
        assert_eq!(r.kernel_ns, r.read_ns, "no stamps asked for: the read time");
    }
}
