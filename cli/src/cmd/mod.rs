//! One module per `pegmarl` subcommand.

pub mod bench;
pub mod config;
pub mod eval_experts;
pub mod render;
