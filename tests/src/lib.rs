//! Cross-process integration tests of the PegMARL service.
