//! PegMARL discriminator service.
