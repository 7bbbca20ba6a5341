//! `pegmarl bench train` end to end on a tiny run: the real launcher, learner and actor
//! processes (mappo, so no discriminator service), then the chunk over both routes.

mod common;

use common::{ok_json_line, pegmarl};

#[test]
fn bench_train_prints_one_json_object_with_every_figure() {
    let figures = ok_json_line(pegmarl([
        "bench",
        "train",
        "--scenario",
        "lava-2",
        "--mode",
        "mappo",
        "--actors",
        "2",
        "--steps",
        "16384",
        "--deliveries",
        "10",
        "--json",
    ]));
    assert_eq!(figures["scenario"], "lava-2");
    assert_eq!(figures["mode"], "mappo");
    assert_eq!(figures["actors"], 2);
    // The preset's 4096-step iterations: exactly 4 of them.
    assert_eq!(figures["steps"], 16384);
    assert_eq!(figures["iterations"], 4);
    for key in [
        "env_steps_per_s",
        "rollout_s",
        "transport_s",
        "ppo_s",
        "iceoryx2_chunk_us",
        "grpc_chunk_us",
        "processes_cpu_s",
    ] {
        let value = figures[key].as_f64().unwrap_or(f64::NAN);
        assert!(
            value.is_finite() && value > 0.0,
            "{key} = {value}: {figures}"
        );
    }
    // mappo calls no discriminator service: only skipping the call is timed.
    let discriminator_s = figures["discriminator_s"].as_f64().unwrap();
    assert!((0.0..1e-3).contains(&discriminator_s), "{figures}");
    // lava-2 share: 16 envs x 128 steps of (G=4, N=2, O=4, P=2, A=5):
    // 128*16*(4 + 8 + 10 + 4 + 2 + 8 + 8) + 16*4 (layout 3: o and o' per row).
    assert_eq!(figures["chunk_bytes"], 104 + 4 * (128 * 16 * 44 + 16 * 4));
}
