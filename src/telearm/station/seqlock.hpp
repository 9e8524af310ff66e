// One writer publishes a plain value; any number of readers copy the latest one. The writer
// never waits for a reader (it only bumps a counter and stores words); a reader that overlapped a
// write copies again. The value lives in relaxed atomic words, so there is no data race in the
// C++ sense (the seqlock of Boehm, "Can seqlocks get along with programming language memory
// models?", 2012). What the Station's control loop publishes its snapshot through.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <cstring>
#include <thread>
#include <type_traits>

namespace telearm::station {

template <class T>
class Seqlock {
  static_assert(std::is_trivially_copyable_v<T>, "a seqlock copies bytes");
  static_assert(std::is_default_constructible_v<T>);
  static constexpr std::size_t kWords = (sizeof(T) + sizeof(std::uint64_t) - 1) / sizeof(std::uint64_t);

 public:
  Seqlock() { store(T{}); }

  /// The single writer. Wait-free: never blocks on readers.
  void store(const T& value) noexcept {
    std::array<std::uint64_t, kWords> buf{};
    std::memcpy(buf.data(), &value, sizeof(T));
    const std::uint64_t s = seq_.load(std::memory_order_relaxed);
    seq_.store(s + 1, std::memory_order_relaxed);  // odd: a write is in progress
    std::atomic_thread_fence(std::memory_order_release);
    for (std::size_t i = 0; i < kWords; ++i) words_[i].store(buf[i], std::memory_order_relaxed);
    seq_.store(s + 2, std::memory_order_release);
  }

  /// Any thread. Retries while a write overlaps (a write takes well under a microsecond); a
  /// reader that keeps meeting one yields, so a writer preempted mid-store gets the CPU back
  /// instead of being starved by spinning readers.
  [[nodiscard]] T load() const noexcept {
    std::array<std::uint64_t, kWords> buf;
    for (int tries = 0;; ++tries) {
      if (tries > 2) std::this_thread::yield();
      const std::uint64_t s0 = seq_.load(std::memory_order_acquire);
      if (s0 & 1U) continue;
      for (std::size_t i = 0; i < kWords; ++i) buf[i] = words_[i].load(std::memory_order_relaxed);
      std::atomic_thread_fence(std::memory_order_acquire);
      if (seq_.load(std::memory_order_relaxed) == s0) break;
    }
    T value;
    std::memcpy(static_cast<void*>(&value), buf.data(), sizeof(T));  // trivially copyable (asserted)
    return value;
  }

  /// Completed writes so far (even counter / 2): cheap change detection.
  [[nodiscard]] std::uint64_t writes() const noexcept { return seq_.load(std::memory_order_acquire) / 2; }

 private:
  std::atomic<std::uint64_t> seq_{0};
  std::array<std::atomic<std::uint64_t>, kWords> words_{};
};

}  // namespace telearm::station
