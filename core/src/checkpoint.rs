//! Versioned, checksummed checkpoint files written atomically.
