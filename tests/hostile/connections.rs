//! Hostile clients: connections.
