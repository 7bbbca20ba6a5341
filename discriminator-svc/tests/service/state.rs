//! Model state across requests and restarts: readers never see a half-updated model, every
//! answer names its version, and a restart from checkpoint answers (and trains) bit-identically.

use crate::support::{Harness, bits, demos, settings, shaped_request, update_request};
use pegmarl_proto::discriminator::v1 as pb;
use std::collections::HashMap;

#[tokio::test]
async fn a_restart_from_checkpoint_answers_and_trains_bit_identically() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = settings();
    s.service.checkpoint_dir = Some(dir.path().to_path_buf());
    let query = shaped_request(1, 500, 4);

    // Uninterrupted run: three updates.
    let mut plain = settings();
    plain.service.checkpoint_dir = None;
    let h = Harness::start(plain, demos()).await;
    let mut c = h.client.clone();
    for k in 0..3 {
        c.update(update_request(300, k)).await.unwrap();
    }
    let uninterrupted = c.shaped_reward(query.clone()).await.unwrap().into_inner();
    assert_eq!(uninterrupted.model_version, 3);
    h.stop().await;

    // Two updates, stop (checkpoint on shutdown), restart, one more update.
    let h = Harness::start(s.clone(), demos()).await;
    let mut c = h.client.clone();
    for k in 0..2 {
        c.update(update_request(300, k)).await.unwrap();
    }
    let before = c.shaped_reward(query.clone()).await.unwrap().into_inner();
    h.stop().await;
    assert!(dir.path().join("discriminator.ckpt").is_file());

    let h = Harness::start(s, demos()).await;
    let mut c = h.client.clone();
    let info = c.info(pb::InfoRequest {}).await.unwrap().into_inner();
    assert_eq!((info.model_version, info.iteration), (2, 2));
    let after = c.shaped_reward(query.clone()).await.unwrap().into_inner();
    assert_eq!(after.model_version, 2);
    assert_eq!(
        bits(&after),
        bits(&before),
        "restored model answers differently"
    );
    c.update(update_request(300, 2)).await.unwrap();
    let resumed = c.shaped_reward(query).await.unwrap().into_inner();
    assert_eq!(resumed.model_version, 3);
    assert_eq!(
        bits(&resumed),
        bits(&uninterrupted),
        "resumed training diverged"
    );
    h.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_readers_see_whole_models_named_by_their_version() {
    let h = Harness::start(settings(), demos()).await;
    let mut c = h.client.clone();
    let query = shaped_request(0, 64, 2);
    let mut reference: HashMap<u64, Vec<u32>> = HashMap::new();
    reference.insert(
        0,
        bits(&c.shaped_reward(query.clone()).await.unwrap().into_inner()),
    );

    // Readers query until they have seen the last version; meanwhile three updates run.
    let updates = 3u64;
    let readers: Vec<_> = (0..8)
        .map(|_| {
            let mut c = h.client.clone();
            let q = query.clone();
            tokio::spawn(async move {
                let mut seen = Vec::new();
                loop {
                    let r = c.shaped_reward(q.clone()).await.unwrap().into_inner();
                    let v = r.model_version;
                    seen.push((v, bits(&r)));
                    if v == updates {
                        return seen;
                    }
                }
            })
        })
        .collect();
    for k in 0..updates {
        let u = c
            .update(update_request(2048, k as u32))
            .await
            .unwrap()
            .into_inner();
        assert_eq!(u.model_version, k + 1);
        let r = c.shaped_reward(query.clone()).await.unwrap().into_inner();
        // No other writer: the answer right after the update is of that version.
        assert_eq!(r.model_version, k + 1);
        reference.insert(k + 1, bits(&r));
    }
    let mut answers = 0;
    for reader in readers {
        let seen = reader.await.unwrap();
        let mut last = 0;
        for (version, values) in seen {
            assert!(
                version >= last,
                "versions went backwards: {last} then {version}"
            );
            last = version;
            assert_eq!(
                &values, &reference[&version],
                "answer of version {version} is not that model's"
            );
            answers += 1;
        }
    }
    assert!(answers >= 8);
    h.stop().await;
}
