//! `pegmarl bench nn`: single-thread MLP throughput at the paper's shapes.
//!
//! Policy: 8 → 64 → 5 tanh (one hidden layer of 64, five actions). Discriminator: 9 → 64 → 64 → 1
//! tanh. Forward, and forward + backward into a zeroed gradient buffer, on one batch; plus the
//! fast and std tanh and an Adam step, to show where the time goes.

use super::{measure, parse_seconds, report};
use clap::Args;
use pegmarl_core::nn::{Activation, Adam, AdamConfig, Mlp, MlpSpec, MlpWorkspace, fastmath};
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::hint::black_box;

/// Options of `pegmarl bench nn`.
#[derive(Debug, Args)]
pub struct NnArgs {
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Seconds per measurement.
    #[arg(long, default_value = "1.0", value_parser = parse_seconds)]
    seconds: f64,
    /// Samples per batch (the JSON keys name it, e.g. `b4096`).
    #[arg(long, default_value_t = 4096, value_parser = clap::value_parser!(u32).range(1..=1_048_576))]
    batch: u32,
    /// Seed of the weights and inputs.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

/// Runs the network benchmarks and prints the figures.
pub fn run(args: &NnArgs) -> anyhow::Result<()> {
    let batch = args.batch as usize;
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(args.seed);
    let mut figures = Vec::new();
    let nets = [
        (
            "policy",
            MlpSpec {
                input: 8,
                hidden: vec![64],
                output: 5,
                activation: Activation::Tanh,
            },
        ),
        (
            "disc",
            MlpSpec {
                input: 9,
                hidden: vec![64, 64],
                output: 1,
                activation: Activation::Tanh,
            },
        ),
    ];
    for (name, spec) in nets {
        let net = Mlp::new(spec, 2f32.sqrt(), 0.01, &mut rng);
        let input: Vec<f32> = (0..batch * net.input_dim())
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let grad_output = vec![1.0 / batch as f32; batch * net.output_dim()];
        let mut grads = vec![0.0; net.num_params()];
        let mut ws = MlpWorkspace::new();

        let (calls, secs) = measure(args.seconds, || {
            black_box(net.forward(black_box(&input), batch, &mut ws));
        });
        figures.push((
            format!("{name}_fwd_b{batch}_samples_per_s"),
            (calls * batch as u64) as f64 / secs,
        ));

        let (calls, secs) = measure(args.seconds, || {
            net.forward(black_box(&input), batch, &mut ws);
            grads.fill(0.0);
            net.backward(&mut ws, &grad_output, &mut grads, None);
            black_box(&grads);
        });
        figures.push((
            format!("{name}_fwd_bwd_b{batch}_samples_per_s"),
            (calls * batch as u64) as f64 / secs,
        ));

        let mut adam = Adam::new(net.num_params(), AdamConfig::default());
        let mut params = net.params().to_vec();
        let (calls, secs) = measure(args.seconds, || {
            adam.step(&mut params, black_box(&grads));
        });
        figures.push((
            format!("{name}_adam_step_params_per_s"),
            (calls * params.len() as u64) as f64 / secs,
        ));
    }

    // One hidden layer's worth of pre-activations for the batch.
    let values: Vec<f32> = (0..batch * 64)
        .map(|_| rng.random_range(-4.0..4.0))
        .collect();
    let mut buffer = values.clone();
    let (calls, secs) = measure(args.seconds, || {
        buffer.copy_from_slice(&values);
        fastmath::tanh_in_place(black_box(&mut buffer));
    });
    figures.push((
        "tanh_fast_values_per_s".to_string(),
        (calls * values.len() as u64) as f64 / secs,
    ));
    let (calls, secs) = measure(args.seconds, || {
        buffer.copy_from_slice(&values);
        black_box(&mut buffer)
            .iter_mut()
            .for_each(|v| *v = v.tanh());
    });
    figures.push((
        "tanh_std_values_per_s".to_string(),
        (calls * values.len() as u64) as f64 / secs,
    ));

    report(&figures, args.json)
}
