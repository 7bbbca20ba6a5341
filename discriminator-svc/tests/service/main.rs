//! The discriminator service's integration tests, as one test binary: each binary links its
//! own copy of the tonic server and client stack, which cost about 20 s of CPU apiece to build
//! when every file below was a binary of its own.

mod binary;
mod goal_holds;
mod rpc;
mod state;
mod support;
mod update_and_shape;
mod views;
