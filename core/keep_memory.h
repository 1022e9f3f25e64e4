// The master's and the worker's heap policy: freed memory stays in the process.
//
// Every tile allocates and frees buffers of tens of kilobytes (pixels, the encoded result, the
// decoded copy) on several threads. glibc's default returns the freed top of each thread's heap to
// the kernel (madvise) once it passes 128 KB and maps large blocks afresh (mmap), so the next tile
// faults the same pages back in, one trap a page. On a virtual machine those traps are dear: on the
// project's 2-vCPU VM, turning both off took figure 8's farm at tile 64 from 1.41-1.45 to 1.20-1.24
// times the one-process time (docs/farm.md, "Speed"). The processes' peak memory is what it was;
// only its return to the kernel waits for the exit.
#pragma once

#include <cstddef>
#include <cstring>
#include <memory>

#if defined(__GLIBC__)
#include <malloc.h>
#endif

namespace solidfarm {

inline void keep_freed_memory() {
#if defined(__GLIBC__)
  mallopt(M_TRIM_THRESHOLD, 256 << 20);  // keep up to 256 MB of freed heap top
  mallopt(M_MMAP_THRESHOLD, 32 << 20);   // blocks under 32 MB (a whole frame is 1 MB) from the heap
#endif
}

/// Touches `bytes` of this thread's heap and frees them, so that its next allocations up to that
/// size reuse pages already mapped instead of faulting each one in (with keep_freed_memory the
/// freed top stays in the process). A worker does this for its socket and render threads before it
/// says READY: its first job's tiles otherwise fault in, page by page, the working set that a
/// long-running worker has kept since (docs/farm.md "Speed": figure 8's point frames on the farm
/// 45.9 to 40.4 ms of dispatch with 8 MB, medians of 8 alternated runs; 2 MB, kPrefaultHeapBytes,
/// the same 40.1 against 40.1, where 8 MB, with an octave variant in the warm-up, cost the run 44 ms
/// more of start-up).
inline void prefault_heap(std::size_t bytes) {
  const std::unique_ptr<char[]> block(new char[bytes]);
  std::memset(block.get(), 0, bytes);
  // The block escapes, so the compiler can elide neither the allocation nor the stores.
  asm volatile("" : : "r"(block.get()) : "memory");
}

}  // namespace solidfarm
