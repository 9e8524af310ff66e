// One thread that runs posted jobs in order, with a bounded queue: what the Station uses so that
// slow work (a device round trip, a SQLite scan, a file save) never runs on the caller's thread.
// Every job is called exactly once: with `run == true` when its turn comes, or with
// `run == false` when the thread stops before reaching it (so a caller waiting on its reply is
// always answered).
#pragma once

#include <condition_variable>
#include <cstddef>
#include <deque>
#include <functional>
#include <mutex>
#include <thread>
#include <utility>

namespace telearm::station {

class JobThread {
 public:
  using Job = std::function<void(bool run)>;

  explicit JobThread(std::size_t max_queued) : max_queued_(max_queued), thread_([this] { loop(); }) {}
  ~JobThread() { stop(); }
  JobThread(const JobThread&) = delete;
  JobThread& operator=(const JobThread&) = delete;

  /// Queues `job`; false (and the job is not called) when the queue is full or stopped.
  [[nodiscard]] bool post(Job job) {
    {
      std::lock_guard lock(mu_);
      if (stop_ || queue_.size() >= max_queued_) return false;
      queue_.push_back(std::move(job));
    }
    cv_.notify_one();
    return true;
  }

  /// Lets the running job finish, cancels the queued ones (run == false), joins. Idempotent.
  void stop() {
    {
      std::lock_guard lock(mu_);
      stop_ = true;
    }
    cv_.notify_one();
    if (thread_.joinable()) thread_.join();
  }

 private:
  void loop() {
    std::unique_lock lock(mu_);
    for (;;) {
      cv_.wait(lock, [&] { return stop_ || !queue_.empty(); });
      if (queue_.empty()) return;
      Job job = std::move(queue_.front());
      queue_.pop_front();
      const bool run = !stop_;
      lock.unlock();
      job(run);
      lock.lock();
    }
  }

  const std::size_t max_queued_;
  std::mutex mu_;
  std::condition_variable cv_;
  std::deque<Job> queue_;
  bool stop_ = false;
  std::thread thread_;  // last: started once everything above exists
};

}  // namespace telearm::station
