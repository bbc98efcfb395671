// Counting replacement of the global operator new/delete, for the tests that
// prove a 1 ms-step path allocates nothing (DESIGN.md "One haptic step").
//
// Include it in exactly one translation unit of a test executable (each
// tests/<module>/test_*.cpp is its own executable). Every operator new in the
// process is counted; a test reads heap_allocations() before and after the
// code under test; heap_allocations_this_thread() counts only the calling
// thread's (for a thread that must not allocate while others may). The aligned
// forms (over-aligned types) are counted too. noinline keeps GCC 12 from pairing the inlined malloc/free
// with new/delete in its (false) mismatched-new-delete warning.
#pragma once

#include <atomic>
#include <cstdlib>
#include <new>

namespace endo::test_support {
inline std::atomic<long> heap_allocation_count{0};
inline std::atomic<long long> heap_allocation_bytes{0};  // bytes asked of operator new, in total
inline thread_local long heap_allocation_count_this_thread = 0;  // constant-initialised: safe in operator new
inline long heap_allocations() { return heap_allocation_count.load(std::memory_order_relaxed); }
inline long heap_allocations_this_thread() { return heap_allocation_count_this_thread; }
inline long long heap_allocated_bytes() { return heap_allocation_bytes.load(std::memory_order_relaxed); }
}  // namespace endo::test_support

[[gnu::noinline]] void* operator new(std::size_t n) {
  endo::test_support::heap_allocation_count.fetch_add(1, std::memory_order_relaxed);
  ++endo::test_support::heap_allocation_count_this_thread;
  endo::test_support::heap_allocation_bytes.fetch_add(static_cast<long long>(n), std::memory_order_relaxed);
  if (void* p = std::malloc(n == 0 ? 1 : n)) return p;
  throw std::bad_alloc();
}
[[gnu::noinline]] void* operator new[](std::size_t n) { return operator new(n); }
// Over-aligned types (alignas > 16, e.g. the haptic rings) come through these.
[[gnu::noinline]] void* operator new(std::size_t n, std::align_val_t al) {
  endo::test_support::heap_allocation_count.fetch_add(1, std::memory_order_relaxed);
  ++endo::test_support::heap_allocation_count_this_thread;
  endo::test_support::heap_allocation_bytes.fetch_add(static_cast<long long>(n), std::memory_order_relaxed);
  const std::size_t a = static_cast<std::size_t>(al);
  if (void* p = std::aligned_alloc(a, (n + a - 1) / a * a + (n == 0 ? a : 0))) return p;
  throw std::bad_alloc();
}
[[gnu::noinline]] void* operator new[](std::size_t n, std::align_val_t al) { return operator new(n, al); }
[[gnu::noinline]] void operator delete(void* p, std::align_val_t) noexcept { std::free(p); }
[[gnu::noinline]] void operator delete[](void* p, std::align_val_t) noexcept { std::free(p); }
[[gnu::noinline]] void operator delete(void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
[[gnu::noinline]] void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
[[gnu::noinline]] void operator delete(void* p) noexcept { std::free(p); }
[[gnu::noinline]] void operator delete[](void* p) noexcept { std::free(p); }
[[gnu::noinline]] void operator delete(void* p, std::size_t) noexcept { std::free(p); }
[[gnu::noinline]] void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
