//! Integration tests across the PegMARL crates live in `tests/tests/`: the learner's
//! discriminator client against a real in-process service on 127.0.0.1:0. The end-to-end test
//! that spawns the `pegmarl` executable lives in `cli/tests/`, where Cargo builds that binary.
