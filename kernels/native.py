"""Native snippets the Warp kernels need where Warp has no builtin: the cluster barrier (whole and
in its two halves), the block's own barrier, a barrier of blocks that are not one cluster, and a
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


# the same barrier in two halves: what a thread computes between them, from its own registers,
# runs while the other blocks of the cluster arrive
_CLUSTER_ARRIVE = """
#if defined(__CUDA_ARCH__) && (__CUDA_ARCH__ >= 900)
asm volatile("barrier.cluster.arrive.release.aligned;" ::: "memory");
#endif
"""
_CLUSTER_WAIT = """
#if defined(__CUDA_ARCH__) && (__CUDA_ARCH__ >= 900)
asm volatile("barrier.cluster.wait.acquire.aligned;" ::: "memory");
#elif defined(__CUDA_ARCH__)
__syncthreads();
#else
WP_TILE_SYNC();
#endif
"""


@wp.func_native(_CLUSTER_ARRIVE)
def cluster_arrive():
    """`cluster_barrier`'s first half: this thread's stores are released to the cluster and it
    has arrived; nothing where the barrier is the block's (before sm_90, the CPU)."""
    ...


@wp.func_native(_CLUSTER_WAIT)
def cluster_wait():
    """`cluster_barrier`'s second half: until every thread of the cluster has arrived (after
    `cluster_arrive`), acquiring their stores; the whole barrier before sm_90 and on the CPU."""
    ...


_BLOCK_BARRIER = """
#if defined(__CUDA_ARCH__)
__syncthreads();
#else
WP_TILE_SYNC();
#endif
"""


@wp.func_native(_BLOCK_BARRIER)
def block_barrier():
    """The thread block's own barrier (in a cluster too: the other blocks go on); a fiber switch
    on the CPU when blocks have several threads."""
    ...


@wp.func_native("t.data.ptr[i] = v;")
def shared_set(t: Any, i: int, v: Any):
    """t[i] = v for a shared tile t, by this thread alone. Warp's own tile element assignment
    synchronises the block after every store, which is undefined (CUDA) or misordered (CPU
    fibers) where threads store different numbers of elements; the kernels' barriers order
    these stores instead."""
    ...


# a barrier of an instance's n thread blocks that are not one cluster (the window kernel's, one a
# window): count at 2b, generation at 2b + 1 in global memory, each block's first thread arriving
# for it (release: every store of the block before it; acquire after), the last one resetting the
# count and starting the next generation. Every block must be resident at once (the caller
# launches no more blocks than the SMs hold). On the CPU the blocks of a launch run one after
# another, and the window kernel launches each window alone there: the block's barrier only.
_GRID_BARRIER = """
#if defined(__CUDA_ARCH__)
__syncthreads();
if (threadIdx.x == 0) {
    int* count = &counter.data[2 * b];
    volatile int* generation = count + 1;
    const int g = *generation;
    __threadfence();
    if (atomicAdd(count, 1) == n - 1) {
        atomicExch(count, 0);
        __threadfence();
        atomicExch((int*)generation, g + 1);
    } else {
        while (*generation == g) {
        }
    }
    __threadfence();
}
__syncthreads();
#else
WP_TILE_SYNC();
#endif
"""


@wp.func_native(_GRID_BARRIER)
def grid_barrier(counter: wp.array(dtype=wp.int32), b: int, n: int):
    """Waits until all n thread blocks of instance b have arrived, each seeing the others' stores."""
    ...


# a spin barrier of the host threads that share an instance on the CPU
# (count at 2b, generation at 2b + 1): release and acquire order every store before it; after
# a short spin the waiting thread yields (yield_fn: libc's sched_yield, which the kernels'
# compiler has no header for; 0: spin only), so that a core shared with other work is not held
_THREAD_BARRIER = """
#if !defined(__CUDA_ARCH__)
int* count = &counter.data[2 * b];
int* generation = count + 1;
const int g = __atomic_load_n(generation, __ATOMIC_ACQUIRE);
if (__atomic_add_fetch(count, 1, __ATOMIC_ACQ_REL) == n) {
    __atomic_store_n(count, 0, __ATOMIC_RELAXED);
    __atomic_store_n(generation, g + 1, __ATOMIC_RELEASE);
} else {
    typedef int yield_t();
    for (int spin = 0; __atomic_load_n(generation, __ATOMIC_ACQUIRE) == g; ++spin) {
        if (spin >= 100 && yield_fn != 0) {
            ((yield_t*)yield_fn)();
        }
#if defined(__x86_64__)
        else {
            __builtin_ia32_pause();
        }
#endif
    }
}
#endif
"""


@wp.func_native(_THREAD_BARRIER)
def thread_barrier(counter: wp.array(dtype=wp.int32), b: int, n: int, yield_fn: wp.uint64):
    """Waits until all n host threads of instance b have arrived (the CPU's threaded kernels)."""
    ...
