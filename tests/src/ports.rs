//! Free loopback ports. Tests run in parallel (nextest runs each in its own
//! process), so a fixed port would collide; the kernel picks a free one.
//!
//! The port is released before it is returned, for the child or session
//! that binds it a moment later: another program could take it in between.
//! On a test machine that race is rare, and the child then fails to bind
//! and says so, which the test reports (see [`crate::child`]).

use std::net::{Ipv4Addr, TcpListener, UdpSocket};

/// A TCP port on 127.0.0.1 that nothing listens on right now.
pub fn free_tcp_port() -> std::io::Result<u16> {
    let listener = TcpListener::bind((Ipv4Addr::LOCALHOST, 0))?;
    Ok(listener.local_addr()?.port())
}

/// A UDP port on 127.0.0.1 that nothing is bound to right now.
pub fn free_udp_port() -> std::io::Result<u16> {
    let socket = UdpSocket::bind((Ipv4Addr::LOCALHOST, 0))?;
    Ok(socket.local_addr()?.port())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ports_can_be_bound_again() {
        let tcp = free_tcp_port().unwrap();
        assert_ne!(tcp, 0);
        TcpListener::bind((Ipv4Addr::LOCALHOST, tcp)).unwrap();
        let udp = free_udp_port().unwrap();
        assert_ne!(udp, 0);
        UdpSocket::bind((Ipv4Addr::LOCALHOST, udp)).unwrap();
    }
}
