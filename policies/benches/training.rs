//! The learners' costs: the batched ensemble against K separate networks, one training step of
//! the agent (5-member ensemble + safety critic, batch 256) with its FLOP rate, and inference
//! for 100 robots.
//!
//! `cargo bench -p fleet-policies --bench training`. Throughput figures are FLOP/s (criterion's
//! "elem/s"), counted as 2 per multiply-accumulate, with backward = 2 × forward.

#![allow(missing_docs)] // criterion_group! generates undocumented functions

use candle_core::{Device, Tensor};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use fleet_framework::prelude::*;
use fleet_framework::rng;
use fleet_policies::Gradients;
use fleet_policies::bf16::Bf16Kernel;
use fleet_policies::{
    Adam, BatchedMlp, Head, LearnedAgent, LearnedAgentConfig, Precision, PretrainingConfig, Trace,
};
use rand::Rng;

#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

const K: usize = 5;
const SIZES: [usize; 4] = [2, 256, 256, 2];

fn random(n: usize, r: &mut FleetRng) -> Vec<f32> {
    (0..n).map(|_| r.random_range(-1.0..1.0)).collect()
}

/// A network with its optimizer and the buffers its updates reuse, as the agent keeps them.
struct Learner {
    net: BatchedMlp,
    opt: Adam,
    trace: Trace,
    grads: Gradients,
}

impl Learner {
    fn new(net: BatchedMlp) -> Self {
        let opt = Adam::new(net.vars(), 3e-4);
        Self { net, opt, trace: Trace::default(), grads: Gradients::default() }
    }

    /// One mean-squared-error step as the agent takes it.
    fn mse_step(&mut self, x: &Tensor, y: &Tensor) {
        let output = self.net.forward_trace_into(x, &mut self.trace).expect("forward");
        let diff = (output - y).expect("diff");
        let d_output = (&diff * (2.0 / diff.elem_count() as f64)).expect("scale");
        self.net.backward_into(&self.trace, &d_output, &mut self.grads).expect("backward");
        self.opt.step_with(self.grads.values()).expect("step");
    }
}

fn bench_ensemble(c: &mut Criterion) {
    let mut r = rng::stream(1, "bench");
    let batched = BatchedMlp::new(K, &SIZES, Head::Tanh, &mut r).expect("mlp");
    let separate: Vec<BatchedMlp> =
        (0..K).map(|_| BatchedMlp::new(1, &SIZES, Head::Tanh, &mut r).expect("mlp")).collect();
    let macs = batched.macs_per_sample();

    let robots = Tensor::from_vec(random(100 * 2, &mut r), (100, 2), &Device::Cpu).expect("x");
    let mut group = c.benchmark_group("ensemble_inference_100_robots");
    group.throughput(Throughput::Elements((2 * K * 100 * macs) as u64));
    group.bench_function("batched", |b| b.iter(|| batched.infer(&robots).expect("forward")));
    group.bench_function("separate", |b| {
        b.iter(|| separate.iter().map(|m| m.infer(&robots).expect("forward")).collect::<Vec<_>>())
    });
    group.finish();

    let batch = 256;
    let x = Tensor::from_vec(random(K * batch * 2, &mut r), (K, batch, 2), &Device::Cpu).expect("x");
    let y = Tensor::from_vec(random(K * batch * 2, &mut r), (K, batch, 2), &Device::Cpu).expect("y");
    let autograd_net = batched.clone();
    let mut batched = Learner::new(batched);
    let mut separate: Vec<Learner> = separate.into_iter().map(Learner::new).collect();
    let xs: Vec<Tensor> =
        (0..K).map(|k| x.narrow(0, k, 1).expect("narrow").contiguous().expect("c")).collect();
    let ys: Vec<Tensor> =
        (0..K).map(|k| y.narrow(0, k, 1).expect("narrow").contiguous().expect("c")).collect();
    let mut group = c.benchmark_group("ensemble_train_step_batch_256");
    group.throughput(Throughput::Elements((3 * 2 * K * batch * macs) as u64));
    // The agent's step: forward with a trace, the written-out backward pass, fused Adam.
    group.bench_function("batched", |b| b.iter(|| batched.mse_step(&x, &y)));
    group.bench_function("separate", |b| {
        b.iter(|| {
            for (k, learner) in separate.iter_mut().enumerate() {
                learner.mse_step(&xs[k], &ys[k]);
            }
        })
    });
    // The same step through candle's autograd, for the side-by-side effect of the backward pass.
    let mut autograd_opt = Adam::new(autograd_net.vars(), 3e-4);
    group.bench_function("batched_autograd", |b| {
        b.iter(|| {
            let loss = candle_nn::loss::mse(&autograd_net.forward(&x).expect("forward"), &y).expect("loss");
            autograd_opt.backward_step(&loss).expect("step");
        })
    });
    group.finish();
}

fn navigation_like_data(n: usize, r: &mut FleetRng) -> Vec<Transition> {
    (0..n)
        .map(|_| {
            let s = vec![r.random_range(0.0..100.0), r.random_range(0.0..100.0)];
            let a = vec![r.random_range(-1.0..1.0), r.random_range(-1.0..1.0)];
            let s2 = vec![s[0] + a[0], s[1] + a[1]];
            let c = r.random_bool(0.3);
            Transition {
                observation: s,
                action: a,
                next_observation: s2,
                reward: 0.0,
                constraint: c,
                success: false,
                done: c,
            }
        })
        .collect()
}

fn bench_agent(c: &mut Criterion) {
    let mut r = rng::stream(2, "bench");
    let spaces = Spaces {
        observation_dims: 2,
        image: None,
        action: ActionSpace::Continuous { low: vec![-1.0; 2], high: vec![1.0; 2] },
    };
    let config = LearnedAgentConfig {
        train_after: Some(0),
        pretraining: PretrainingConfig {
            demonstrations: 2000,
            policy_steps: 0,
            constraint_data: 10_000,
            critic_steps: 0,
            ..PretrainingConfig::default()
        },
        ..LearnedAgentConfig::default()
    };
    let demos = navigation_like_data(2000, &mut r);
    let constraint = navigation_like_data(10_000, &mut r);
    let mut agent =
        LearnedAgent::new(config.clone(), spaces.clone(), 10, &demos, &constraint, rng::stream(3, "agent"))
            .expect("agent");
    let half = LearnedAgentConfig { precision: Precision::Bf16, ..config };
    let mut half =
        LearnedAgent::new(half, spaces, 10, &demos, &constraint, rng::stream(3, "agent")).expect("agent");
    // What benches/compare_pytorch.sh divides the rates by: the nominal f32 peak, and the peaks
    // measured here (f32 fused multiply-adds, and the bf16 instruction where the CPU has it).
    let threads = fleet_policies::cpu::learner_threads();
    match fleet_policies::cpu::f32_peak(threads) {
        Some(peak) => eprintln!("f32_peak_gflops={:.1} ({peak})", peak.gflops()),
        None => eprintln!("f32_peak_gflops=unknown"),
    }
    let measured = fleet_policies::cpu::calibration();
    eprintln!("measured_f32_peak_gflops={:.1} ({measured})", measured.peak_gflops("F32", threads));
    eprintln!("measured_bf16_peak_gflops={:.1}", measured.peak_gflops("Bf16", threads));

    // Policy step: fwd + bwd of K members. Critic step: π(s′) (K members), the target twins,
    // then fwd + bwd of the twins. Per sample and member: 66,560 MACs (ensemble), 66,816 (critic).
    let (me, mc, b) = (66_560usize, 66_816usize, 256usize);
    let flops = 2 * (3 * K * b * me + K * b * me + 2 * b * mc + 3 * 2 * b * mc);
    let mut group = c.benchmark_group("agent_train_step_batch_256");
    group.throughput(Throughput::Elements(flops as u64));
    let mut t = 0;
    group.bench_function("ensemble5+safety_critic", |bch| {
        bch.iter(|| {
            t += 1;
            agent.train(t)
        })
    });
    // The same step with bf16 products: by the AVX512-BF16 instruction where the CPU has it,
    // then emulated (the same bits, in f32 arithmetic).
    let chosen = fleet_policies::bf16::kernel();
    eprintln!("bf16_kernel={}", chosen.name());
    if chosen == Bf16Kernel::Instruction {
        group.bench_function("ensemble5+safety_critic/bf16", |bch| {
            bch.iter(|| {
                t += 1;
                half.train(t)
            })
        });
    }
    fleet_policies::bf16::set_kernel(Bf16Kernel::Emulated).expect("the emulation runs anywhere");
    group.bench_function("ensemble5+safety_critic/bf16_emulated", |bch| {
        bch.iter(|| {
            t += 1;
            half.train(t)
        })
    });
    let _ = fleet_policies::bf16::set_kernel(chosen);
    group.finish();

    let mut obs = Batch::zeros(100, 2);
    obs.as_mut_slice()
        .copy_from_slice(&random(200, &mut r).iter().map(|v| 50.0 + 50.0 * v).collect::<Vec<_>>());
    let mut actions = Batch::zeros(100, 2);
    let mut metrics = vec![RobotMetrics::default(); 100];
    let mut group = c.benchmark_group("agent_inference_100_robots");
    group.bench_function("act+estimate", |bch| {
        bch.iter(|| {
            agent.act(&obs, &mut actions);
            agent.estimate(&obs, &actions, &mut metrics);
        })
    });
    group.finish();
}

criterion_group!(benches, bench_ensemble, bench_agent);
criterion_main!(benches);
