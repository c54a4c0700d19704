#!/usr/bin/env bash
# One training step of the learning agent (5-member ensemble + twin-Q safety critic, batch 256)
# in our kernels (criterion bench `agent_train_step_batch_256/ensemble5+safety_critic`, in f32, in
# bf16 by the AVX512-BF16 instruction where the CPU has it, and in bf16 emulated: the same bits)
# beside the same step in PyTorch on CPU (benches/pytorch_train_step.py: f32, f32 with denormals
# flushed, and bf16 autocast), in one run, at 1 and 2 threads, each with its share of the peak
# measured on this machine for its arithmetic (f32 fused multiply-adds, or VDPBF16PS) and of the
# nominal f32 peak.
#
# Run from anywhere: bash benches/compare_pytorch.sh   (THREADS="1 2" by default)
# First run sets up target/pytorch-venv (~2.5 GB download, see below); later runs reuse it.
#
# Installing torch from PyPI (the only index reachable here): PyPI's x86_64 Linux wheel is the
# CUDA build, and a plain `pip install torch` (2.15.0) pulls ~2.5 GB of nvidia-*/triton wheels on
# top of the 539 MB torch wheel (5.3 GB installed). `--no-deps` plus the small Python deps does
# NOT work: libtorch_cpu.so itself links libcudart/libcupti, and libtorch_cuda.so (loaded
# unconditionally) links cuBLAS, cuDNN, cuFFT, cuSPARSE(Lt), NCCL, NVRTC, nvSHMEM and cuFile, so
# `import torch` fails with "libcudart.so.13: cannot open shared object file". What works is
# torch --no-deps plus exactly the NVIDIA libraries it links, pinned to what torch 2.15.0
# resolves to; that skips triton, cuSOLVER (loaded lazily), cuda-bindings and headers (~0.5 GB
# less to download, 1.3 GB less on disk). No GPU is needed or used. If that import check fails
# (e.g. TORCH_VERSION changed), it falls back to the plain install.
set -euo pipefail
cd "$(dirname "$0")/.."

VENV=target/pytorch-venv
TORCH_VERSION=${TORCH_VERSION:-2.15.0}
THREADS=${THREADS:-"1 2"}
EST=target/criterion/agent_train_step_batch_256/ensemble5+safety_critic/new/estimates.json
EST_BF16=target/criterion/agent_train_step_batch_256/ensemble5+safety_critic_bf16/new/estimates.json
EST_BF16EM=target/criterion/agent_train_step_batch_256/ensemble5+safety_critic_bf16_emulated/new/estimates.json
FLOPS=955252736 # per step, as counted in policies/benches/training.rs

if ! "$VENV/bin/python" -c "import torch" 2>/dev/null; then
    python3 -m venv "$VENV"
    pip=("$VENV/bin/pip" install --disable-pip-version-check --quiet --no-warn-conflicts)
    "${pip[@]}" --no-deps "torch==$TORCH_VERSION" \
        nvidia-cuda-runtime==13.2.86 nvidia-cuda-cupti==13.2.86 nvidia-cuda-nvrtc==13.2.86 \
        nvidia-cublas==13.4.1.3 nvidia-cudnn-cu13==9.26.0.51 nvidia-cufft==12.2.0.57 \
        nvidia-cusparse==12.7.10.12 nvidia-cusparselt-cu13==0.8.1 nvidia-nvjitlink==13.5.79 \
        nvidia-nccl-cu13==2.30.7 nvidia-nvshmem-cu13==3.7.2 nvidia-cufile==1.17.1.22
    "${pip[@]}" filelock typing-extensions sympy networkx jinja2 fsspec
    "$VENV/bin/python" -c "import torch" 2>/dev/null || "${pip[@]}" "torch==$TORCH_VERSION"
fi
echo "torch $("$VENV/bin/python" -W ignore -c 'import torch; print(torch.__version__)')" >&2

cargo bench -p fleet-policies --bench training --no-run >&2
marker=$(mktemp)
log=$(mktemp)
median_ms() { "$VENV/bin/python" -c "import json,sys; print(json.load(open(sys.argv[1]))['median']['point_estimate'] / 1e6)" "$1"; }
torch_ms() { sed -E 's/.*pytorch_train_step_ms=([0-9.]+).*/\1/' <<<"$1"; }
rows=()
for t in $THREADS; do
    touch "$marker"
    RAYON_NUM_THREADS=$t cargo bench -p fleet-policies --bench training -- agent_train_step 2>&1 | tee "$log" >&2
    # Criterion prints the mean's interval; the median (ns) is in its estimates.json.
    for e in "$EST" "$EST_BF16EM"; do
        [ "$e" -nt "$marker" ] || { echo "no fresh $e" >&2; exit 1; }
    done
    peak=$(sed -nE 's/^f32_peak_gflops=([0-9.]+).*/\1/p' "$log" | head -1)
    [ -n "$peak" ] || peak=nan
    mpeak=$(sed -nE 's/^measured_f32_peak_gflops=([0-9.]+).*/\1/p' "$log" | head -1)
    mbpeak=$(sed -nE 's/^measured_bf16_peak_gflops=([0-9.]+).*/\1/p' "$log" | head -1)
    candle_ms=$(median_ms "$EST")
    # The instruction's row runs only where the CPU has it.
    if [ "$EST_BF16" -nt "$marker" ]; then candle_bf16_ms=$(median_ms "$EST_BF16"); else candle_bf16_ms=nan; fi
    candle_bf16em_ms=$(median_ms "$EST_BF16EM")
    line=$("$VENV/bin/python" benches/pytorch_train_step.py --threads "$t")
    echo "$line" >&2
    torch_f32_ms=$(torch_ms "$line")
    # PyTorch again with subnormal floats flushed to zero, as our kernels flush them.
    line=$("$VENV/bin/python" benches/pytorch_train_step.py --threads "$t" --flush-denormal)
    echo "$line" >&2
    flush_ms=$(torch_ms "$line")
    # bf16 autocast: far slower on a CPU without bf16 units, so fewer steps.
    line=$("$VENV/bin/python" benches/pytorch_train_step.py --threads "$t" --autocast-bf16 --steps 20 --reps 3 --warmup 5)
    echo "$line" >&2
    autocast_ms=$(torch_ms "$line")
    rows+=("$(awk -v t="$t" -v c="$candle_ms" -v cb="$candle_bf16_ms" -v ce="$candle_bf16em_ms" -v p="$torch_f32_ms" -v q="$flush_ms" \
        -v a="$autocast_ms" -v f="$FLOPS" -v peak="$peak" -v mp="$mpeak" -v mb="$mbpeak" '
        function share(ms, of) { return (of == "nan" || ms == "nan") ? "-" : sprintf("%.0f%%", 100 * f / ms / 1e6 / of) }
        function ms(v) { return v == "nan" ? "      -" : sprintf("%7.3f", v) }
        BEGIN {
            best = p < q ? p : q
            printf "%7s %s (%4s|%4s) %s (%4s) %s (%4s) %s (%4s|%4s) %7.3f %s (%4s) %6.2f %6s\n", t, ms(c), share(c, mp), share(c, peak), ms(cb), share(cb, mb), ms(ce), share(ce, mp), ms(p), share(best, mp), share(best, peak), q, ms(a), share(a, mb), best / c, (cb == "nan" ? "-" : sprintf("%.2f", c / cb))
        }')")
done
rm -f "$marker" "$log"

echo "(measured|nominal): share of the peak measured here for the arithmetic (f32 FMAs, or VDPBF16PS for bf16 by the instruction) | of the nominal f32 peak, at that thread count (policies/src/cpu.rs)"
echo "threads  ours_f32_ms  ours_bf16_ms  ours_bf16em_ms  pytorch_ms  pytorch_ftz  pytorch_bf16ac  pytorch/ours  f32/bf16"
echo "  (bf16: by AVX512-BF16; bf16em: the same bits emulated in f32 arithmetic; bf16ac: PyTorch's torch.autocast(cpu, bfloat16); pytorch/ours: the faster PyTorch f32 over our f32, >1: ours faster; f32/bf16: our f32 step over our bf16 one)"
printf '%s\n' "${rows[@]}"
