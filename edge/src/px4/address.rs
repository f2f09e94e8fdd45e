//! Connection strings, as PX4, MAVProxy and pymavlink users write them.
//!
//! | string | meaning |
//! |---|---|
//! | `udpin:HOST:PORT` | bind `HOST:PORT` and listen; replies go to the sender of the last datagram received (PX4 SITL and PX4's onboard UDP link send to `14540`). `udp:` is accepted as an alias, as in pymavlink. Port 0 binds an ephemeral port ([`super::Px4Link::local_addr`] tells which). |
//! | `udpout:HOST:PORT` | send to `HOST:PORT` from an ephemeral port (loopback targets bind loopback only) and accept replies there. |
//! | `serial:DEVICE:BAUD` | e.g. `serial:/dev/ttyACM0:921600`: the device opened at BAUD, 8N1 (the transport, feature `service`); frames are reassembled from the byte stream. |
//!
//! IPv6 hosts go in brackets: `udpin:[::1]:14540`.

use std::fmt;
use std::str::FromStr;

use thiserror::Error;

/// A parsed connection string.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ConnectionAddress {
    /// Listen on `host:port`, reply to the last sender.
    UdpIn {
        /// Host or address to bind.
        host: String,
        /// Port to bind (0 = ephemeral).
        port: u16,
    },
    /// Send to `host:port`.
    UdpOut {
        /// Host or address of the autopilot.
        host: String,
        /// Its port (not 0).
        port: u16,
    },
    /// A serial device (not supported by this build's transport).
    Serial {
        /// Device path.
        device: String,
        /// Baud rate (> 0).
        baud: u32,
    },
}

/// Why a connection string does not parse.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum AddressError {
    /// No `scheme:` prefix.
    #[error("connection string {0:?} has no scheme (udpin:, udpout:, serial:)")]
    MissingScheme(String),
    /// A scheme this build does not know.
    #[error("unknown connection scheme {0:?} (udpin, udpout, serial)")]
    UnknownScheme(String),
    /// `HOST:PORT` or `DEVICE:BAUD` lacks its second part.
    #[error("connection string {0:?} lacks :PORT or :BAUD")]
    MissingPort(String),
    /// The host or device is empty.
    #[error("connection string {0:?} has an empty host or device")]
    EmptyHost(String),
    /// The port is not a number in 0..=65535 (1.. for udpout).
    #[error("invalid port {0:?}")]
    BadPort(String),
    /// The baud rate is not a positive number.
    #[error("invalid baud rate {0:?}")]
    BadBaud(String),
}

fn split_host_port(text: &str, whole: &str) -> Result<(String, String), AddressError> {
    let (host, port) = text
        .rsplit_once(':')
        .ok_or_else(|| AddressError::MissingPort(whole.to_owned()))?;
    let host = host
        .strip_prefix('[')
        .and_then(|h| h.strip_suffix(']'))
        .unwrap_or(host);
    if host.is_empty() {
        return Err(AddressError::EmptyHost(whole.to_owned()));
    }
    Ok((host.to_owned(), port.to_owned()))
}

impl FromStr for ConnectionAddress {
    type Err = AddressError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let (scheme, rest) = text
            .split_once(':')
            .ok_or_else(|| AddressError::MissingScheme(text.to_owned()))?;
        match scheme.to_ascii_lowercase().as_str() {
            "udpin" | "udp" | "udpout" => {
                let (host, port) = split_host_port(rest, text)?;
                let port: u16 = port.parse().map_err(|_| AddressError::BadPort(port))?;
                if scheme.eq_ignore_ascii_case("udpout") {
                    if port == 0 {
                        return Err(AddressError::BadPort("0".to_owned()));
                    }
                    Ok(ConnectionAddress::UdpOut { host, port })
                } else {
                    Ok(ConnectionAddress::UdpIn { host, port })
                }
            }
            "serial" => {
                let (device, baud) = split_host_port(rest, text)?;
                match baud.parse::<u32>() {
                    Ok(b) if b > 0 => Ok(ConnectionAddress::Serial { device, baud: b }),
                    _ => Err(AddressError::BadBaud(baud)),
                }
            }
            _ => Err(AddressError::UnknownScheme(scheme.to_owned())),
        }
    }
}

fn bracket(host: &str) -> String {
    if host.contains(':') {
        format!("[{host}]")
    } else {
        host.to_owned()
    }
}

impl fmt::Display for ConnectionAddress {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConnectionAddress::UdpIn { host, port } => write!(f, "udpin:{}:{port}", bracket(host)),
            ConnectionAddress::UdpOut { host, port } => {
                write!(f, "udpout:{}:{port}", bracket(host))
            }
            ConnectionAddress::Serial { device, baud } => write!(f, "serial:{device}:{baud}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<ConnectionAddress, AddressError> {
        text.parse()
    }

    #[test]
    fn parses_the_three_forms() {
        assert_eq!(
            parse("udpin:0.0.0.0:14540"),
            Ok(ConnectionAddress::UdpIn {
                host: "0.0.0.0".into(),
                port: 14540
            })
        );
        assert_eq!(
            parse("udpout:192.168.1.10:14580"),
            Ok(ConnectionAddress::UdpOut {
                host: "192.168.1.10".into(),
                port: 14580
            })
        );
        assert_eq!(
            parse("serial:/dev/ttyACM0:921600"),
            Ok(ConnectionAddress::Serial {
                device: "/dev/ttyACM0".into(),
                baud: 921_600
            })
        );
        assert_eq!(
            parse("udp:localhost:14550"),
            Ok(ConnectionAddress::UdpIn {
                host: "localhost".into(),
                port: 14550
            })
        );
        assert_eq!(
            parse("udpin:[::1]:14540"),
            Ok(ConnectionAddress::UdpIn {
                host: "::1".into(),
                port: 14540
            })
        );
    }

    #[test]
    fn display_round_trips() {
        for text in [
            "udpin:0.0.0.0:14540",
            "udpout:10.0.0.2:14580",
            "serial:/dev/ttyUSB0:57600",
            "udpin:[::1]:0",
        ] {
            assert_eq!(parse(text).unwrap().to_string(), text);
        }
    }

    #[test]
    fn rejects_bad_strings_with_a_reason() {
        assert!(matches!(
            parse("0.0.0.0:14540"),
            Err(AddressError::UnknownScheme(_))
        ));
        assert!(matches!(
            parse("localhost"),
            Err(AddressError::MissingScheme(_))
        ));
        assert!(matches!(
            parse("tcp:1.2.3.4:5760"),
            Err(AddressError::UnknownScheme(_))
        ));
        assert!(matches!(
            parse("udpin:14540"),
            Err(AddressError::MissingPort(_))
        ));
        assert!(matches!(
            parse("udpin::14540"),
            Err(AddressError::EmptyHost(_))
        ));
        assert!(matches!(
            parse("udpin:h:70000"),
            Err(AddressError::BadPort(_))
        ));
        assert!(matches!(parse("udpout:h:0"), Err(AddressError::BadPort(_))));
        assert!(matches!(
            parse("serial:/dev/ttyS0:fast"),
            Err(AddressError::BadBaud(_))
        ));
        assert!(matches!(
            parse("serial:/dev/ttyS0:0"),
            Err(AddressError::BadBaud(_))
        ));
        assert!(matches!(
            parse("serial::115200"),
            Err(AddressError::EmptyHost(_))
        ));
    }
}
