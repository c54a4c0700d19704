#!/usr/bin/env python3
"""One training step of the learning agent, in PyTorch on CPU (float32).

The same step as criterion's `agent_train_step_batch_256/ensemble5+safety_critic`
(policies/benches/training.rs, agent in policies/src/learned.rs):
  (a) a 5-member ensemble of MLPs 2→256→256→2 (ReLU, tanh head), weights stacked [K, in, out]
      and run as batched matmuls, MSE against targets, one Adam step (lr 3e-4), each member on
      its own batch of 256;
  (b) a twin-Q safety critic 4→256→256→1 (ReLU, sigmoid head) on concat(s, a), batch 256, with
      target c + mask·0.5·max(Q1', Q2')(s', π(s')) where π(s') is the ensemble mean (no grad),
      loss = sum of the two MSEs, one Adam step, then a soft update of the target twins (τ 2e-4).

Run: target/pytorch-venv/bin/python benches/pytorch_train_step.py [--threads N]
(benches/compare_pytorch.sh sets up the venv and runs this beside the Rust bench.)
With --autocast-bf16 the forward passes run under torch.autocast("cpu", dtype=torch.bfloat16), as
a PyTorch user trains in bf16 on a CPU (the batched products in bf16, the weights, Adam and the
losses in f32).
Prints one line: pytorch_train_step_ms=<median ms> gflops=<rate> threads=<n> flush_denormal=<bool>
autocast_bf16=<bool>
"""

import argparse
import contextlib
import statistics
import time
import warnings

# numpy is optional for torch and not installed in the venv; silence the import-time notice.
warnings.filterwarnings("ignore", message="Failed to initialize NumPy")
import torch  # noqa: E402

K, B = 5, 256
ENSEMBLE, CRITIC = [2, 256, 256, 2], [4, 256, 256, 1]
LR, GAMMA, TAU = 3e-4, 0.5, 2e-4
# As counted in training.rs: 2 FLOPs per MAC, backward = 2 × forward.
ME, MC = 66_560, 66_816
FLOPS = 2 * (3 * K * B * ME + K * B * ME + 2 * B * MC + 3 * 2 * B * MC)


class BatchedMlp:
    """`members` MLPs with weights [members, in, out] and biases [members, 1, out], like ours."""

    def __init__(self, members, sizes, head):
        self.members, self.head, self.layers = members, head, []
        for fan_in, fan_out in zip(sizes, sizes[1:]):
            bound = fan_in**-0.5  # PyTorch Linear's init, as BatchedMlp::new does
            w = torch.empty(members, fan_in, fan_out).uniform_(-bound, bound).requires_grad_()
            b = torch.empty(members, 1, fan_out).uniform_(-bound, bound).requires_grad_()
            self.layers.append((w, b))

    def params(self):
        return [p for layer in self.layers for p in layer]

    def forward(self, x):
        if x.dim() == 2:  # one batch fed to every member, as BatchedMlp::forward does
            x = x.unsqueeze(0).expand(self.members, -1, -1)
        h = x
        for i, (w, b) in enumerate(self.layers):
            h = torch.baddbmm(b, h, w)  # b + h @ w, batched over members
            if i < len(self.layers) - 1:
                h = torch.relu(h)
        return self.head(h)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=torch.get_num_threads())
    ap.add_argument("--steps", type=int, default=200, help="steps per repetition")
    ap.add_argument("--reps", type=int, default=5, help="repetitions (the median is reported)")
    ap.add_argument("--warmup", type=int, default=50)
    ap.add_argument("--flush-denormal", action="store_true",
                    help="torch.set_flush_denormal(True): subnormal floats become 0, as ours are flushed")
    ap.add_argument("--autocast-bf16", action="store_true",
                    help="forward passes under torch.autocast('cpu', dtype=torch.bfloat16)")
    args = ap.parse_args()
    autocast = (lambda: torch.autocast("cpu", dtype=torch.bfloat16)) if args.autocast_bf16 else contextlib.nullcontext
    torch.set_num_threads(args.threads)
    if args.flush_denormal and not torch.set_flush_denormal(True):
        raise SystemExit("this CPU does not support flushing denormals")
    torch.manual_seed(0)

    ensemble = BatchedMlp(K, ENSEMBLE, torch.tanh)
    twins = BatchedMlp(2, CRITIC, torch.sigmoid)
    target = BatchedMlp(2, CRITIC, torch.sigmoid)
    with torch.no_grad():
        for t, p in zip(target.params(), twins.params()):
            t.requires_grad_(False).copy_(p)
    # Adam with no weight decay = candle's AdamW with weight_decay 0; PyTorch's default (for-loop)
    # implementation on CPU, as a user would get it.
    policy_opt = torch.optim.Adam(ensemble.params(), lr=LR)
    critic_opt = torch.optim.Adam(twins.params(), lr=LR)

    # Data pools the size of the Rust bench's (2000 demonstrations, 10,000 constraint
    # transitions); each step draws fresh batches from them, as the agent samples its memories.
    demo_s, demo_a = torch.rand(2000, 2) * 2 - 1, torch.rand(2000, 2) * 2 - 1
    mem_s, mem_a, mem_s2 = torch.rand(10_000, 2) * 2 - 1, torch.rand(10_000, 2) * 2 - 1, torch.rand(10_000, 2) * 2 - 1
    mem_c = (torch.rand(10_000, 1) < 0.3).float()
    mem_mask = 1 - mem_c  # done = constraint in the bench's data

    def step():
        # (a) Policy: every member on its own batch.
        i = torch.randint(0, 2000, (K, B))
        with autocast():
            out = ensemble.forward(demo_s[i])
        loss = torch.nn.functional.mse_loss(out.float(), demo_a[i])
        policy_opt.zero_grad(set_to_none=True)
        loss.backward()
        policy_opt.step()
        loss.item()  # the agent reads the loss back too
        # (b) Safety critic.
        j = torch.randint(0, 10_000, (B,))
        s, a, s2, c, m = mem_s[j], mem_a[j], mem_s2[j], mem_c[j], mem_mask[j]
        with torch.no_grad(), autocast():
            a2 = ensemble.forward(s2).mean(0)
            next_q = target.forward(torch.cat([s2, a2.to(s2.dtype)], 1)).amax(0).float()  # risk critic: max of twins
            y = c + m * GAMMA * next_q
        with autocast():
            q = twins.forward(torch.cat([s, a], 1)).float()  # [2, B, 1]
        closs = (q - y).square().mean() * 2  # = MSE(Q1) + MSE(Q2)
        critic_opt.zero_grad(set_to_none=True)
        closs.backward()
        critic_opt.step()
        with torch.no_grad():
            for t, p in zip(target.params(), twins.params()):
                t.lerp_(p, TAU)  # t ← (1 − τ)·t + τ·p

    for _ in range(args.warmup):
        step()
    times = []
    for _ in range(args.reps):
        start = time.perf_counter()
        for _ in range(args.steps):
            step()
        times.append((time.perf_counter() - start) / args.steps)
    med = statistics.median(times)
    print(f"pytorch_train_step_ms={med * 1e3:.4f} gflops={FLOPS / med / 1e9:.2f} threads={torch.get_num_threads()}"
          f" flush_denormal={args.flush_denormal} autocast_bf16={args.autocast_bf16}")


if __name__ == "__main__":
    main()
