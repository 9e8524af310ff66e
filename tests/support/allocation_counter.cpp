// Replacement global operator new/delete that count allocations (see allocation_counter.hpp).
// Link into one test binary only: a program may replace these functions once.
#include "allocation_counter.hpp"

#include <atomic>
#include <cstdlib>
#include <new>

namespace {
std::atomic<long> g_allocations{0};
// Per thread too: a hot path on one thread can be checked while other threads (I/O, senders) allocate.
thread_local long t_allocations = 0;
}

void* operator new(std::size_t n) {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  ++t_allocations;
  if (void* p = std::malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }

namespace telearm::testing {
long allocation_count() noexcept { return g_allocations.load(); }
long thread_allocation_count() noexcept { return t_allocations; }
}  // namespace telearm::testing
