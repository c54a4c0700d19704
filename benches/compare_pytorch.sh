#!/usr/bin/env bash
# One training step of the learning agent (5-member ensemble + twin-Q safety critic, batch 256)
# in candle (criterion bench `agent_train_step_batch_256/ensemble5+safety_critic`) beside the
# same step in PyTorch on CPU (benches/pytorch_train_step.py), in one run, at 1 and 2 threads.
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
rows=()
for t in $THREADS; do
    touch "$marker"
    RAYON_NUM_THREADS=$t cargo bench -p fleet-policies --bench training -- agent_train_step >&2
    # Criterion prints the mean's interval; the median (ns) is in its estimates.json.
    [ "$EST" -nt "$marker" ] || { echo "no fresh $EST" >&2; exit 1; }
    candle_ms=$("$VENV/bin/python" -c "import json,sys; print(json.load(open(sys.argv[1]))['median']['point_estimate'] / 1e6)" "$EST")
    line=$("$VENV/bin/python" benches/pytorch_train_step.py --threads "$t")
    echo "$line" >&2
    torch_ms=$(sed -E 's/.*pytorch_train_step_ms=([0-9.]+).*/\1/' <<<"$line")
    # PyTorch again with subnormal floats flushed to zero, as our kernels flush them.
    line=$("$VENV/bin/python" benches/pytorch_train_step.py --threads "$t" --flush-denormal)
    echo "$line" >&2
    flush_ms=$(sed -E 's/.*pytorch_train_step_ms=([0-9.]+).*/\1/' <<<"$line")
    rows+=("$(awk -v t="$t" -v c="$candle_ms" -v p="$torch_ms" -v q="$flush_ms" -v f="$FLOPS" \
        'BEGIN { printf "%7s %10.3f %11.3f %6.2f %12.3f %6.2f %13.1f %14.1f", t, c, p, p / c, q, q / c, f / c / 1e6, f / (p < q ? p : q) / 1e6 }')")
done
rm -f "$marker"

echo "threads   candle_ms  pytorch_ms  ratio  pytorch_ftz  ratio  candle_GFLOPs  pytorch_GFLOPs   (ratio = PyTorch/candle, >1: ours faster; ftz: PyTorch with set_flush_denormal(True); pytorch_GFLOPs: the faster of its two)"
printf '%s\n' "${rows[@]}"
