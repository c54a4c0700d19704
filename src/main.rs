//! The `fleet` command line: run, check and evaluate fleet-learning scenes (see [`fleet::cli`]).

use std::process::ExitCode;

// The learners allocate and free large tensors every step; mimalloc reuses that memory where the
// system allocator returns it to the kernel and faults it back in (see BENCHMARKS.md).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    fleet::cli::main()
}
