//! One module per `pegmarl` subcommand.

pub mod bench;
pub mod config;
pub mod demos;
pub mod env;
pub mod eval;
pub mod eval_experts;
pub mod inspect;
pub mod plot;
pub mod render;
pub mod tls;
pub mod train;
