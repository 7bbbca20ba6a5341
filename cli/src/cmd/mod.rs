//! One module per `pegmarl` subcommand.

pub mod config;
