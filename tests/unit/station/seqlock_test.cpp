// The seqlock the Station publishes its snapshot through: readers racing one writer only ever
// see whole values (every word from the same store), and the writer never waits for them.
#include "telearm/station/seqlock.hpp"

#include <gtest/gtest.h>

#include <array>
#include <atomic>
#include <thread>
#include <vector>

namespace telearm::station {
namespace {

struct Big {  // about the size of a StationSnapshot, with a default initializer as it has
  std::array<std::uint64_t, 500> w{};
  double tag = -1;
};

TEST(Seqlock, ReadersRacingTheWriterSeeOnlyWholeValues) {
  Seqlock<Big> lock;
  EXPECT_EQ(lock.load().tag, -1);  // starts as a default value
  std::atomic<bool> stop{false};
  std::atomic<std::uint64_t> torn{0}, reads{0};
  std::vector<std::thread> readers;
  for (int r = 0; r < 3; ++r)
    readers.emplace_back([&] {
      std::uint64_t last = 0;
      while (!stop.load()) {
        const Big b = lock.load();
        bool whole = static_cast<double>(b.w[0]) == b.tag || b.tag == -1;
        for (std::uint64_t v : b.w) whole = whole && v == b.w[0];
        if (!whole) ++torn;
        if (b.w[0] < last) ++torn;  // never older than what this reader saw before
        last = b.w[0];
        ++reads;
      }
    });
  Big b;
  for (std::uint64_t k = 1; k <= 200000; ++k) {
    b.w.fill(k);
    b.tag = static_cast<double>(k);
    lock.store(b);
  }
  while (reads.load() < 1000) std::this_thread::yield();  // the readers did run
  stop = true;
  for (auto& t : readers) t.join();
  EXPECT_EQ(torn.load(), 0u);
  EXPECT_EQ(lock.load().w[0], 200000u);
  EXPECT_EQ(lock.writes(), 200001u);  // the constructor's default value is the first
}

}  // namespace
}  // namespace telearm::station
