// Counts every global operator new in the test binary that links allocation_counter.cpp, so a
// test can prove a hot path does not allocate.
#pragma once

namespace telearm::testing {
long allocation_count() noexcept;
long thread_allocation_count() noexcept;  // only the calling thread's allocations
}  // namespace telearm::testing
