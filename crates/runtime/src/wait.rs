//! Waits on descriptors with high-resolution timeouts, and which socket errors only mean
//! "nothing to read now".

/// The most descriptors [`wait_any_readable`] takes (its poll set lives on the stack: no
/// allocation in a loop).
pub const MAX_FDS: usize = 8;

/// Waits until `fd` is readable or `timeout` has passed; true if readable.
///
/// Uses ppoll, whose timeout is a high-resolution timer: a socket's SO_RCVTIMEO counts in
/// scheduler ticks (4 ms at HZ=250) and cannot time a 1 ms cycle.
pub fn wait_readable(
    fd: std::os::fd::BorrowedFd<'_>,
    timeout: core::time::Duration,
) -> std::io::Result<bool> {
    use std::os::fd::AsRawFd;
    wait_any_readable(&[fd.as_raw_fd()], timeout)
}

/// Waits until one of `fds` (at most [`MAX_FDS`], else an error: none is left out) is
/// readable or `timeout` has passed; true if one is.
///
/// For sub-millisecond deadlines on iceoryx2 listeners (see [`Subscriber::raw_fd`]): the
/// WaitSet rounds its timeouts up to whole milliseconds (epoll), too coarse inside a 1 ms
/// cycle.
pub fn wait_any_readable(
    fds: &[std::os::fd::RawFd],
    timeout: core::time::Duration,
) -> std::io::Result<bool> {
    let mut pfds = [libc::pollfd {
        fd: -1,
        events: libc::POLLIN,
        revents: 0,
    }; MAX_FDS];
    if fds.len() > MAX_FDS {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!(
                "cannot wait on {} descriptors at once (at most {MAX_FDS})",
                fds.len()
            ),
        ));
    }
    let n = fds.len();
    for (p, &fd) in pfds.iter_mut().zip(fds) {
        p.fd = fd;
    }
    let ts = libc::timespec {
        tv_sec: timeout.as_secs() as libc::time_t,
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    // SAFETY: pollfds and a timespec we own, no signal mask change.
    let rc = unsafe { libc::ppoll(pfds.as_mut_ptr(), n as libc::nfds_t, &ts, core::ptr::null()) };
    match rc {
        -1 => {
            let e = std::io::Error::last_os_error();
            if e.kind() == std::io::ErrorKind::Interrupted {
                Ok(false)
            } else {
                Err(e)
            }
        }
        0 => Ok(false),
        _ => Ok(true),
    }
}

/// True for socket errors that only mean "nothing to read now": a timeout, a signal, or an
/// ICMP port-unreachable left by a peer that is not (yet, or any more) listening.
pub fn is_transient(e: &std::io::Error) -> bool {
    use std::io::ErrorKind::*;
    matches!(
        e.kind(),
        WouldBlock | TimedOut | Interrupted | ConnectionRefused
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::fd::AsRawFd;
    use std::time::Duration;

    #[test]
    fn more_descriptors_than_the_poll_set_holds_are_refused_not_dropped() {
        let sockets: Vec<_> = (0..=MAX_FDS)
            .map(|_| std::net::UdpSocket::bind("127.0.0.1:0").unwrap())
            .collect();
        let fds: Vec<_> = sockets.iter().map(|s| s.as_raw_fd()).collect();
        let e = wait_any_readable(&fds, Duration::from_millis(1)).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::InvalidInput);
        // The last one of a full set is waited on: a datagram to it wakes the wait.
        let last = &sockets[MAX_FDS - 1];
        sockets[0]
            .send_to(b"x", last.local_addr().unwrap())
            .unwrap();
        assert!(wait_any_readable(&fds[..MAX_FDS], Duration::from_secs(5)).unwrap());
    }
}
