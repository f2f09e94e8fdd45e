//! Flight metrics (in progress).
