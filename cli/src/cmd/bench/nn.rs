//! `pegmarl bench nn`: single-thread MLP throughput at the paper's shapes.
//!
//! Policy: 8 → 64 → 5 tanh (one hidden layer of 64, five actions). Discriminator: 9 → 64 → 64 → 1
//! tanh. Forward, and forward + backward into a zeroed gradient buffer, on one batch; plus the
//! fast and std tanh and an Adam step, to show where the time goes.

use super::{measure, parse_seconds, report};
use clap::Args;
use pegmarl_nn::{Activation, Adam, AdamConfig, Mlp, MlpSpec, MlpWorkspace, fastmath};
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
    /// Run only the measurements whose name contains this text (e.g. `policy_fwd`).
    #[arg(long)]
    filter: Option<String>,
    /// Seed of the weights and inputs.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

/// Collects `(name, rate)` figures, skipping the ones the filter excludes.
struct Figures<'a> {
    args: &'a NnArgs,
    figures: Vec<(String, f64)>,
}

impl Figures<'_> {
    /// Times `step` (which processes `units` items per call) and records items per wall-clock
    /// second as `{name}_per_s` and, where the OS reports thread CPU time, items per second of CPU
    /// time actually received as `{name}_per_cpu_s`.
    fn rate(&mut self, name: &str, units: usize, step: impl FnMut()) {
        let wanted = self.args.filter.as_deref().is_none_or(|f| name.contains(f));
        if !wanted {
            return;
        }
        let m = measure(self.args.seconds, step);
        let items = (m.calls * units as u64) as f64;
        self.figures
            .push((format!("{name}_per_s"), items / m.wall_s));
        if let Some(cpu) = m.cpu_s {
            self.figures
                .push((format!("{name}_per_cpu_s"), items / cpu));
        }
    }
}

/// Runs the network benchmarks and prints the figures.
pub fn run(args: &NnArgs) -> anyhow::Result<()> {
    let batch = args.batch as usize;
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(args.seed);
    let mut out = Figures {
        args,
        figures: Vec::new(),
    };
    let nets = [("policy", 8, vec![64], 5), ("disc", 9, vec![64, 64], 1)];
    for (name, input, hidden, output) in nets {
        let spec = MlpSpec {
            input,
            hidden,
            output,
            activation: Activation::Tanh,
        };
        let net = Mlp::new(spec, 2f32.sqrt(), 0.01, &mut rng);
        let input: Vec<f32> = (0..batch * net.input_dim())
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let grad_output = vec![1.0 / batch as f32; batch * net.output_dim()];
        let mut grads = vec![0.0; net.num_params()];
        let mut ws = MlpWorkspace::new();

        out.rate(&format!("{name}_fwd_b{batch}_samples"), batch, || {
            black_box(net.forward(black_box(&input), batch, &mut ws));
        });
        out.rate(&format!("{name}_fwd_bwd_b{batch}_samples"), batch, || {
            net.forward(black_box(&input), batch, &mut ws);
            grads.fill(0.0);
            net.backward(&mut ws, &grad_output, &mut grads, None);
            black_box(&grads);
        });
        let mut adam = Adam::new(net.num_params(), AdamConfig::default());
        let mut params = net.params().to_vec();
        out.rate(&format!("{name}_adam_step_params"), params.len(), || {
            adam.step(&mut params, black_box(&grads));
        });
    }

    // One 64-unit hidden layer's worth of pre-activations for the batch.
    let values: Vec<f32> = (0..batch * 64)
        .map(|_| rng.random_range(-4.0..4.0))
        .collect();
    let mut buffer = values.clone();
    out.rate("tanh_fast_values", values.len(), || {
        buffer.copy_from_slice(&values);
        fastmath::tanh_in_place(black_box(&mut buffer));
    });
    out.rate("tanh_std_values", values.len(), || {
        buffer.copy_from_slice(&values);
        black_box(&mut buffer)
            .iter_mut()
            .for_each(|v| *v = v.tanh());
    });

    report(&out.figures, args.json)
}
