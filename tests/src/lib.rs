//! What the workspace's tests share, in one place instead of a copy per
//! crate, and (under `tests/`) the tests that run several of Fly0's
//! binaries together.
//!
//! * [`wait`]: bounded waits. A test never waits forever: a wait that runs
//!   out fails with a [`wait::TimedOut`] naming what it waited for, and
//!   [`within!`] turns that into the test's failure message.
//! * [`ports`]: free loopback ports for a child or a session to listen on.
//! * [`child`]: a child process that is killed and reaped when the test
//!   ends however it ends, and whose stderr is kept for the failure message.
//! * [`vars`]: environment variables for code that reads them through a
//!   lookup function.
//!
//! This crate depends on none of Fly0's crates, so that each of them can use
//! it as a dev-dependency (a dev-dependency that depended on the crate under
//! test would link a second copy of it into that crate's unit tests, with
//! types that do not match). Fixtures built from a crate's own types live in
//! that crate: `fly0_edge::test_support` (feature `test-support`).

pub mod child;
pub mod ports;
pub mod vars;
pub mod wait;

pub use child::{ChildError, ChildGuard};
pub use ports::{free_tcp_port, free_udp_port};
pub use wait::{wait_until, wait_until_async, within, TimedOut};
