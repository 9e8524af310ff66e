// Waiting on a condition with a deadline, for tests that must pass on a busy machine: polls
// every 5 ms and checks once more at the deadline.
#pragma once

#include <chrono>
#include <thread>

namespace telearm::testing {

template <class Pred>
bool eventually(Pred pred, std::chrono::milliseconds timeout) {
  const auto end = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < end) {
    if (pred()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return pred();
}

}  // namespace telearm::testing
