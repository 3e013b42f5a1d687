//! Offline simulation protocols.
