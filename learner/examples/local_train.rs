//! Quick local experiment: `cargo run --release -p pegmarl-learner --example local_train -- SCENARIO MODE STEPS SEED`
//! (starts an in-process discriminator service with BFS demonstrations unless mode = mappo).

use pegmarl_core::config::RunConfig;
use pegmarl_core::demo::expert::bfs_demo_set;
use pegmarl_core::mode::Mode;
use pegmarl_discriminator::{Discriminator, ServiceSettings, serve};
use pegmarl_learner::discriminator_client::DiscriminatorClient;
use pegmarl_learner::in_process::train_local;
use pegmarl_learner::trainer::Trainer;

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let scenario = args.get(1).map_or("lava-2", String::as_str).to_owned();
    let mode: Mode = args.get(2).map_or("pegmarl", String::as_str).parse()?;
    let steps: u64 = args.get(3).map_or(Ok(500_000), |s| s.parse())?;
    let seed: u64 = args.get(4).map_or(Ok(1), |s| s.parse())?;
    let mut config = RunConfig::preset(&scenario, mode);
    config.total_env_steps = steps;
    config.seed = seed;
    let client = if mode.uses_discriminator() {
        let demos = bfs_demo_set(&scenario, 100, seed)?;
        let d = Discriminator::new(ServiceSettings::from_run_config(&config), demos)?;
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
        let addr = listener.local_addr()?;
        tokio::spawn(serve(d, listener, std::future::pending()));
        let spec = pegmarl_core::env::scenario_spec(&scenario)?;
        Some(
            DiscriminatorClient::connect(
                &format!("http://{addr}"),
                &config.service,
                &spec,
                mode,
                config.discriminator.view,
            )
            .await?,
        )
    } else {
        None
    };
    let mut trainer = Trainer::new(config, client)?;
    train_local(
        &mut trainer,
        None,
        |m| {
            if m.iteration % 10 == 0 {
                println!(
                    "it {:4} steps {:8} ret {:6.3} succ {:4.2} ent {:5.3} d {:5.3} dbar {:5.3} sps {:8.0}",
                    m.iteration, m.env_steps, m.mean_return, m.success_rate, m.entropy, m.d_behavior_mean, m.d_transition_mean, m.env_steps_per_s
                );
            }
        },
        |_| false,
    )
    .await?;
    Ok(())
}
