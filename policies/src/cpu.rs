//! What this machine's CPU offers the learners' kernels: the vector instructions found at run
//! time, and the f32 peak they bound a run's arithmetic by.
//!
//! The peak of one core is lanes × FMA units × 2 (an FMA is two operations) × clock. Lanes come
//! from the widest instruction set the matrix products use here (`gemm` picks its AVX-512
//! kernels when the CPU has AVX-512F, else AVX2 with FMA); FMA units per core are not reported
//! by the CPU and are taken from its vendor, family and model (below); the clock is the base
//! clock where the kernel publishes it, else the nominal one in the model name, else what
//! `/proc/cpuinfo` says the clock is (on a virtual machine, the host's nominal clock). A core
//! that boosts above it can exceed "100%" of this peak for a while: [`calibration`] measures
//! instead what a core sustains, f32 and bf16, in a few milliseconds once per process.

use std::fmt;

/// The f32 peak of the cores a learner runs on.
#[derive(Clone, Debug, PartialEq)]
pub struct F32Peak {
    /// The instruction set the products use (`"AVX-512"`, `"AVX2+FMA"`, `"SSE"`).
    pub isa: &'static str,
    /// f32 lanes of one vector register of it.
    pub lanes: u32,
    /// Vector FMA units per core, at that width.
    pub fma_units: u32,
    /// Clock in GHz.
    pub ghz: f64,
    /// Where the clock was read.
    pub clock_source: &'static str,
    /// Threads (cores) the learner uses.
    pub threads: usize,
}

impl F32Peak {
    /// GFLOP/s of all `threads` cores.
    pub fn gflops(&self) -> f64 {
        f64::from(self.lanes * self.fma_units * 2) * self.ghz * self.threads as f64
    }
}

impl fmt::Display for F32Peak {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}: {} lanes × {} FMA units × 2 × {:.3} GHz ({}) × {} thread{}",
            self.isa,
            self.lanes,
            self.fma_units,
            self.ghz,
            self.clock_source,
            self.threads,
            if self.threads == 1 { "" } else { "s" }
        )
    }
}

/// What a core of this machine sustains, measured by [`calibration`].
#[derive(Clone, Debug, PartialEq)]
pub struct Calibration {
    /// f32 fused multiply-adds, GFLOP/s of one core (two operations each), at the widest
    /// vectors the CPU has.
    pub f32_gflops: f64,
    /// `VDPBF16PS`, GFLOP/s of one core (32 multiply-adds each); `None` without AVX512-BF16.
    pub bf16_gflops: Option<f64>,
    /// Seconds of one 256 × 256 × 256 product in f32 (`gemm`).
    pub f32_product_seconds: f64,
    /// Seconds of the same product in bf16, by this process's kernel ([`crate::bf16::kernel`]).
    pub bf16_product_seconds: f64,
}

impl Calibration {
    /// How many times as long a bf16 product takes as an f32 one here.
    pub fn emulated_slowdown(&self) -> f64 {
        self.bf16_product_seconds / self.f32_product_seconds
    }

    /// The measured peak of `threads` cores for products in `precision` ("F32" or "Bf16"): the
    /// bf16 instruction's where it computes them, else f32 fused multiply-adds (what the
    /// emulation is made of).
    pub fn peak_gflops(&self, precision: &str, threads: usize) -> f64 {
        let per_core = match (precision, self.bf16_gflops) {
            ("Bf16", Some(bf16)) if crate::bf16::kernel() == crate::bf16::Bf16Kernel::Instruction => bf16,
            _ => self.f32_gflops,
        };
        per_core * threads.max(1) as f64
    }
}

impl fmt::Display for Calibration {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "measured: f32 FMA {:.1} GFLOP/s a core", self.f32_gflops)?;
        if let Some(bf16) = self.bf16_gflops {
            write!(f, ", VDPBF16PS {bf16:.1}")?;
        }
        write!(
            f,
            "; a 256³ product {:.3} ms in f32, {:.3} ms in bf16 ({})",
            self.f32_product_seconds * 1e3,
            self.bf16_product_seconds * 1e3,
            crate::bf16::kernel().name()
        )
    }
}

/// Measures this machine's [`Calibration`] on the calling thread, the first time it is asked
/// (about 10 ms: each loop's best of five runs of about a millisecond).
pub fn calibration() -> &'static Calibration {
    static MEASURED: std::sync::OnceLock<Calibration> = std::sync::OnceLock::new();
    MEASURED.get_or_init(|| {
        let best_of = |f: &mut dyn FnMut() -> u64| {
            (0..5)
                .map(|_| {
                    let started = std::time::Instant::now();
                    let work = f();
                    (work, started.elapsed().as_secs_f64().max(1e-9))
                })
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .expect("invariant: five runs")
        };
        let gflops = |(flops, seconds): (u64, f64)| flops as f64 / seconds / 1e9;
        let f32_gflops =
            gflops(best_of(&mut || std::hint::black_box(crate::kernels::throughput::f32_fma(50_000)).0));
        let bf16_gflops = crate::kernels::throughput::bf16_dot(0).map(|_| {
            gflops(best_of(&mut || {
                std::hint::black_box(crate::kernels::throughput::bf16_dot(50_000)).map_or(0, |r| r.0)
            }))
        });
        let n = 256;
        let a: Vec<f32> = (0..n * n).map(|i| ((i * 7919) % 1000) as f32 / 500.0 - 1.0).collect();
        let mut dst = vec![0.0f32; n * n];
        let view = crate::kernels::View::new(&a, n, n);
        let f32_product_seconds = best_of(&mut || {
            crate::kernels::product(&mut dst, false, view, view);
            0
        })
        .1;
        let bf16_product_seconds = best_of(&mut || {
            crate::kernels::product_bf16(crate::bf16::kernel(), &mut dst, false, view, view);
            0
        })
        .1;
        Calibration { f32_gflops, bf16_gflops, f32_product_seconds, bf16_product_seconds }
    })
}

/// The threads the learners' kernels run on: rayon's pool (`RAYON_NUM_THREADS`, else one per
/// core).
pub fn learner_threads() -> usize {
    rayon::current_num_threads()
}

/// The instruction set extensions found at run time that the kernels can use, by their Linux
/// names (`avx2`, `fma`, `avx512f`, `avx512_bf16`, `amx_bf16`, `amx_tile`).
pub fn features() -> Vec<&'static str> {
    let mut found = Vec::new();
    #[cfg(target_arch = "x86_64")]
    {
        macro_rules! check {
            ($($feature:tt => $name:literal),*) => {
                $(if std::arch::is_x86_feature_detected!($feature) { found.push($name); })*
            };
        }
        check!("avx2" => "avx2", "fma" => "fma", "avx512f" => "avx512f", "avx512bf16" => "avx512_bf16");
        // The standard library does not detect AMX yet: Linux lists it among the CPU's flags.
        let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
        let flags = cpuinfo.lines().find_map(|line| line.strip_prefix("flags")).unwrap_or("");
        for amx in ["amx_bf16", "amx_tile"] {
            if flags.split_whitespace().any(|f| f == amx) {
                found.push(amx);
            }
        }
    }
    found
}

/// The instruction set the matrix products dispatch on, given the CPU's `features` (as
/// [`features`] names them): `"AVX-512"`, `"AVX2+FMA"` or `"SSE"`.
pub fn kernel_isa(features: &[&str]) -> &'static str {
    let has = |name: &str| features.contains(&name);
    if has("avx512f") {
        "AVX-512"
    } else if has("avx2") && has("fma") {
        "AVX2+FMA"
    } else {
        "SSE"
    }
}

/// The f32 peak of `threads` cores of this machine, or `None` where it cannot be told (not
/// x86-64, or no clock found).
pub fn f32_peak(threads: usize) -> Option<F32Peak> {
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let base = std::fs::read_to_string("/sys/devices/system/cpu/cpu0/cpufreq/base_frequency").ok();
    let features = features();
    peak_of(&features, &cpuinfo, base.as_deref(), threads)
}

/// [`f32_peak`] from what the machine said: its features, `/proc/cpuinfo`'s text and the
/// kernel's base frequency (kHz), if it publishes one.
fn peak_of(features: &[&str], cpuinfo: &str, base_khz: Option<&str>, threads: usize) -> Option<F32Peak> {
    if !cfg!(target_arch = "x86_64") {
        return None;
    }
    let has = |name: &str| features.contains(&name);
    let field = |name: &str| {
        cpuinfo.lines().find_map(|line| {
            let (key, value) = line.split_once(':')?;
            (key.trim() == name).then(|| value.trim().to_owned())
        })
    };
    let vendor = field("vendor_id").unwrap_or_default();
    let family: u32 = field("cpu family").and_then(|v| v.parse().ok()).unwrap_or(0);
    let model: u32 = field("model").and_then(|v| v.parse().ok()).unwrap_or(0);
    let amd = vendor == "AuthenticAMD";
    let (isa, lanes, fma_units) = if has("avx512f") {
        // Zen 4 runs 512-bit operations through its 256-bit units in two halves; Intel's server
        // cores since Skylake-SP and Zen 5 have two 512-bit FMA units.
        ("AVX-512", 16, if amd && family == 0x19 { 1 } else { 2 })
    } else if has("avx2") && has("fma") {
        // Two 256-bit FMA units since Haswell and Zen 2; Zen and Zen+ split 256-bit operations
        // over two 128-bit units.
        ("AVX2+FMA", 8, if amd && family == 0x17 && model < 0x30 { 1 } else { 2 })
    } else {
        // SSE: one 4-lane multiply and one add per cycle, the work of one FMA unit.
        ("SSE", 4, 1)
    };
    let (ghz, clock_source) = clock(base_khz, field("model name").as_deref(), field("cpu MHz"))?;
    Some(F32Peak { isa, lanes, fma_units, ghz, clock_source, threads: threads.max(1) })
}

/// The clock in GHz and where it was read: the kernel's base frequency, the nominal clock of the
/// model name ("… @ 2.10GHz"), or the clock `/proc/cpuinfo` reports.
fn clock(
    base_khz: Option<&str>,
    model_name: Option<&str>,
    cpu_mhz: Option<String>,
) -> Option<(f64, &'static str)> {
    let positive = |v: f64| (v.is_finite() && v > 0.0).then_some(v);
    if let Some(khz) = base_khz.and_then(|t| t.trim().parse::<f64>().ok()).and_then(positive) {
        return Some((khz / 1e6, "the base clock in cpufreq"));
    }
    if let Some(name) = model_name
        && let Some((_, tail)) = name.rsplit_once('@')
        && let Some(number) = tail.trim().strip_suffix("GHz")
        && let Some(ghz) = number.trim().parse::<f64>().ok().and_then(positive)
    {
        return Some((ghz, "the nominal clock in the model name"));
    }
    let mhz = cpu_mhz?.parse::<f64>().ok().and_then(positive)?;
    Some((mhz / 1e3, "cpu MHz in /proc/cpuinfo"))
}

#[cfg(test)]
mod tests {
    use super::*;

    const EPYC: &str = "processor\t: 0\nvendor_id\t: AuthenticAMD\ncpu family\t: 25\nmodel\t\t: 1\nmodel name\t: AMD EPYC\ncpu MHz\t\t: 2445.410\n";
    const XEON: &str = "processor\t: 0\nvendor_id\t: GenuineIntel\ncpu family\t: 6\nmodel\t\t: 143\nmodel name\t: Intel(R) Xeon(R) Platinum 8481C CPU @ 2.70GHz\ncpu MHz\t\t: 2699.998\n";

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn the_peak_is_lanes_times_fma_units_times_two_times_the_clock() {
        let zen3 = peak_of(&["avx2", "fma"], EPYC, None, 2).expect("a peak");
        assert_eq!((zen3.isa, zen3.lanes, zen3.fma_units), ("AVX2+FMA", 8, 2));
        assert_eq!(zen3.clock_source, "cpu MHz in /proc/cpuinfo");
        assert!((zen3.gflops() - 8.0 * 2.0 * 2.0 * 2.445_41 * 2.0).abs() < 1e-9, "{}", zen3.gflops());
        assert!(zen3.to_string().starts_with("AVX2+FMA: 8 lanes × 2 FMA units × 2 × 2.445 GHz"), "{zen3}");

        let spr = peak_of(&["avx2", "fma", "avx512f", "amx_bf16"], XEON, None, 1).expect("a peak");
        assert_eq!((spr.isa, spr.lanes, spr.fma_units), ("AVX-512", 16, 2));
        assert_eq!((spr.ghz, spr.clock_source), (2.7, "the nominal clock in the model name"));
        assert!((spr.gflops() - 172.8).abs() < 1e-9);

        // The kernel's base clock comes first; Zen 4's AVX-512 is one unit wide.
        let zen4 = EPYC.replace("model\t\t: 1", "model\t\t: 17");
        let zen4 = peak_of(&["avx2", "fma", "avx512f"], &zen4, Some("2400000\n"), 2).expect("a peak");
        assert_eq!((zen4.fma_units, zen4.ghz, zen4.clock_source), (1, 2.4, "the base clock in cpufreq"));
        // Zen+ splits its 256-bit operations.
        let zen1 = EPYC.replace("cpu family\t: 25", "cpu family\t: 23");
        assert_eq!(peak_of(&["avx2", "fma"], &zen1, None, 1).map(|p| p.fma_units), Some(1));
        // No clock, no peak.
        assert_eq!(peak_of(&["avx2", "fma"], "vendor_id : AuthenticAMD\n", None, 1), None);
    }

    #[test]
    fn the_calibration_measures_positive_rates_and_the_bf16_instruction_where_it_is() {
        let measured = calibration();
        eprintln!("{measured}");
        assert!(measured.f32_gflops > 0.1 && measured.f32_gflops < 1e4, "{measured}");
        assert_eq!(measured.bf16_gflops.is_some(), crate::bf16::has_instruction(), "{measured}");
        assert!(measured.f32_product_seconds > 0.0 && measured.bf16_product_seconds > 0.0);
        assert!(measured.emulated_slowdown().is_finite());
        // Asked again, the same measurement (once per process).
        assert!(std::ptr::eq(measured, calibration()));
        assert_eq!(measured.peak_gflops("F32", 2), 2.0 * measured.f32_gflops);
    }

    #[test]
    fn this_machine_reports_what_it_has() {
        let found = features();
        // Every feature reported is one of those the kernels ask about, at most once.
        for f in &found {
            assert!(["avx2", "fma", "avx512f", "avx512_bf16", "amx_bf16", "amx_tile"].contains(f), "{f}");
            assert_eq!(found.iter().filter(|g| *g == f).count(), 1);
        }
        if let Some(peak) = f32_peak(2) {
            assert!(peak.gflops() > 1.0 && peak.gflops() < 1e5, "{peak}");
        }
    }
}
