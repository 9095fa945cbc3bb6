//! Hostile clients: keys.
