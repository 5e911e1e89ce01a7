"""Native snippets the Warp kernels need where Warp has no builtin: the cluster barrier and a
plain store into a shared-memory tile."""

from typing import Any

import warp as wp

_CLUSTER_BARRIER = """
#if defined(__CUDA_ARCH__) && (__CUDA_ARCH__ >= 900)
// release/acquire: every block of the cluster sees the global writes made before it
asm volatile("barrier.cluster.arrive.release.aligned;" ::: "memory");
asm volatile("barrier.cluster.wait.acquire.aligned;" ::: "memory");
#elif defined(__CUDA_ARCH__)
__syncthreads();
#else
WP_TILE_SYNC();
#endif
"""


@wp.func_native(_CLUSTER_BARRIER)
def cluster_barrier():
    """The thread-block cluster's barrier on CUDA (the block's when clusters are of one); a fiber
    switch on the CPU when blocks have several threads."""
    ...


@wp.func_native("t.data.ptr[i] = v;")
def shared_set(t: Any, i: int, v: Any):
    """t[i] = v for a shared tile t, by this thread alone. Warp's own tile element assignment
    synchronises the block after every store, which is undefined (CUDA) or misordered (CPU
    fibers) where threads store different numbers of elements; the kernels' barriers order
    these stores instead."""
    ...
