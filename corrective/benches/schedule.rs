//! The anytime scheduler: 5,000 sampling iterations on the default sanding task, with the
//! confidence of the prior alone (most samples low, few candidates feasible) and after enough
//! corrections-free executions that every sample outside the painted strokes is confident
//! (many candidates reach the margin check).
//!
//!     cargo bench -p fleet-corrective --bench schedule

#![allow(missing_docs)] // criterion_group! generates undocumented functions

use criterion::{Criterion, criterion_group, criterion_main};
use fleet_corrective::confidence::{ConfidenceConfig, ConfidenceModel, Observations};
use fleet_corrective::demonstrations::{Phase, SandingTaskConfig, demonstrations};
use fleet_corrective::schedule::{SamplingConfig, optimize};
use fleet_corrective::study::{StudyConfig, Trial, run_trial, run_trial_batch};
use fleet_corrective::warping::{TaskModel, WarpWeights};
use fleet_framework::rng::stream;

fn bench(c: &mut Criterion) {
    let task = SandingTaskConfig::default();
    let demos = demonstrations(&task, &mut stream(1, "demonstrations"));
    let model = TaskModel::learn(&demos, &WarpWeights::default(), 3, 2.0);
    let confidence = ConfidenceModel::new(&model.variance, ConfidenceConfig::default());
    let prior = confidence.confidence(&Observations::new(model.len()));
    let mut observations = Observations::new(model.len());
    for _ in 0..300 {
        let z: Vec<Option<bool>> =
            model.phases.iter().map(|p| Some(matches!(p, Phase::Pass(k) if *k < 3))).collect();
        observations.record(&z);
    }
    let learned = confidence.confidence(&observations);
    let config = SamplingConfig::default();
    let mut group = c.benchmark_group("schedule");
    group.sample_size(10);
    for (name, conf) in [("5000_iterations_prior", &prior), ("5000_iterations_learned", &learned)] {
        let mut rng = stream(2, "sampling");
        group.bench_function(name, |b| b.iter(|| optimize(&model, conf, None, &config, &mut rng)));
    }
    group.finish();

    // The tick-by-tick plugin against the paper's loop without the ECS, the same trial (the task
    // at 4 Hz, 10 pairs, 50 samples per schedule): what one app.update() per control step costs.
    let small = SandingTaskConfig { sample_rate: 4.0, ..Default::default() };
    let demos = demonstrations(&small, &mut stream(1, "demonstrations"));
    let model = TaskModel::learn(&demos, &WarpWeights::default(), 3, 2.0);
    let study = StudyConfig { trials: 1, executions: 20, sampling_iterations: 50, ..StudyConfig::default() };
    let confidence = ConfidenceConfig::default();
    let mut group = c.benchmark_group("trial");
    group.sample_size(10);
    group.bench_function("ticks", |b| {
        b.iter(|| {
            run_trial(
                Trial { model: &model, task: &small, confidence, study: &study, seed: 1, number: 0 },
                || {},
            )
        })
    });
    group.bench_function("batch", |b| {
        b.iter(|| {
            run_trial_batch(Trial {
                model: &model,
                task: &small,
                confidence,
                study: &study,
                seed: 1,
                number: 0,
            })
        })
    });
    // The same at the study's settings (10 Hz, 5,000 samples per schedule), 4 pairs.
    let task = SandingTaskConfig::default();
    let model = TaskModel::learn(
        &demonstrations(&task, &mut stream(1, "demonstrations")),
        &WarpWeights::default(),
        3,
        2.0,
    );
    let study = StudyConfig { trials: 1, executions: 8, ..StudyConfig::default() };
    group.bench_function("ticks_study_settings", |b| {
        b.iter(|| {
            run_trial(
                Trial { model: &model, task: &task, confidence, study: &study, seed: 1, number: 0 },
                || {},
            )
        })
    });
    group.bench_function("batch_study_settings", |b| {
        b.iter(|| {
            run_trial_batch(Trial {
                model: &model,
                task: &task,
                confidence,
                study: &study,
                seed: 1,
                number: 0,
            })
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
