//! One module per `pegmarl` subcommand.

pub mod bench;
pub mod config;
