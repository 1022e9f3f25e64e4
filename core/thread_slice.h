// The scheduler's time slice of the calling thread (Linux 6.12+, EEVDF's per-task slice through
// sched_setattr's sched_runtime). A farm's messages pass through a chain of short-lived wake-ups
// (the worker's socket thread, ZeroMQ's I/O threads, the master's poll loop) on hosts whose cores
// are busy with render threads; under EEVDF a woken thread with the default slice (3 ms) waits
// for the render thread's slice to run out, so each lease's round trip took 1-3.5 ms on a 2-core
// host (docs/farm.md "Leases"). A thread that asks for a short slice preempts on waking (the
// kernel's PREEMPT_SHORT) and, being short-lived, costs the renders nothing but its own work.
// Only the slice changes: the policy stays SCHED_OTHER and the nice value is kept, so no
// privilege is needed. On older kernels the call fails with EINVAL and nothing changes.
#pragma once

#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdint>

namespace solidfarm {

/// A slice for the threads that only pass messages on: the kernel's shortest (0.1 ms).
inline constexpr std::chrono::microseconds kMessageThreadSlice{100};

/// Asks the kernel to give the calling thread `slice` at a time; zero restores the default.
/// The threads this thread creates afterwards inherit it (and processes it starts, until they
/// set their own). Returns false, changing nothing, where the kernel has no per-task slice.
inline bool set_thread_slice(std::chrono::nanoseconds slice) {
#ifdef SYS_sched_setattr
  // The kernel's struct sched_attr, first version (linux/sched/types.h, which clashes with
  // glibc's sched.h; glibc 2.36 has no wrapper for the call).
  struct {
    std::uint32_t size;
    std::uint32_t sched_policy;
    std::uint64_t sched_flags;
    std::int32_t sched_nice;
    std::uint32_t sched_priority;
    std::uint64_t sched_runtime;
    std::uint64_t sched_deadline;
    std::uint64_t sched_period;
  } attr{};
  static_assert(sizeof attr == 48);
  attr.size = sizeof attr;
  attr.sched_policy = 0;  // SCHED_OTHER
  errno = 0;
  const int nice = getpriority(PRIO_PROCESS, 0);  // of this thread: Linux's nice is per thread
  if (errno != 0) return false;
  attr.sched_nice = nice;
  attr.sched_runtime = static_cast<std::uint64_t>(slice.count());
  return syscall(SYS_sched_setattr, 0, &attr, 0) == 0;
#else
  (void)slice;
  return false;
#endif
}

}  // namespace solidfarm
