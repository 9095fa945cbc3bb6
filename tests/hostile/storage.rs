//! Hostile clients: storage.
