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

}  // namespace solidfarm
