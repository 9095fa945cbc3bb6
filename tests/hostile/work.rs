//! Hostile clients: work.
