"""XLA settings shared by the sweeps, the behaviour runs and the golden hashes (a leaf module)."""

#: One single-threaded XLA process per core: Eigen's thread pool and XLA's intra-op parallelism
#: off. The sweeps run each training process this way, pinned to one core with ``taskset``.
SINGLE_THREAD_XLA = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
