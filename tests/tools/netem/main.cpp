// main.cpp — telearm-netem: the impaired-network TCP proxy of netem_proxy.hpp as a program, for
// tests that put a browser or a WebSocket client between themselves and `telearm run`
// (docs/netem.md).
//
// stdout: exactly one first line `listening HOST:PORT` once it accepts (tests wait on it), then
// one JSON line per `stats` command. stderr: a message per bad stdin line (nothing changes).
// stdin: set KEY=VALUE... | stall MS | drop | stats | quit. It runs until SIGINT or SIGTERM, `quit`,
// or, with --exit-on-stdin-eof, stdin closing.
#include <signal.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <cstdio>
#include <iostream>
#include <mutex>
#include <string>
#include <thread>

#include "netem_proxy.hpp"

namespace {

namespace netem = telearm::netem;

// The per-direction options of one impairment: --NAME sets both directions, --up-NAME and
// --down-NAME one (and win over --NAME).
struct LinkFlag {
  const char* name;
  const char* help;
  std::int64_t hi;
  std::int64_t netem::LinkOptions::*member;
};

constexpr LinkFlag kLinkFlags[] = {
    {"delay-ms", "One-way delay added to every chunk, ms", netem::kMaxDelayMs, &netem::LinkOptions::delay_ms},
    {"jitter-ms", "Extra delay per chunk, uniform in [0, N] ms (seeded; never reorders)", netem::kMaxDelayMs,
     &netem::LinkOptions::jitter_ms},
    {"rate-bytes-s", "Bandwidth cap, bytes/s, shared by all connections (0: unlimited)", netem::kMaxRateBytesS,
     &netem::LinkOptions::rate_bytes_s},
    {"stall-every-ms", "Start a stall every N ms after start (0: none)", netem::kMaxDelayMs, &netem::LinkOptions::stall_every_ms},
    {"stall-ms", "Each periodic stall holds all delivery N ms (less than --stall-every-ms)", netem::kMaxDelayMs,
     &netem::LinkOptions::stall_ms},
};

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "telearm-netem: a TCP proxy that delays, jitters, rate-limits, stalls and drops connections (docs/netem.md).\n"
      "The first stdout line is `listening HOST:PORT`; stdin takes set KEY=VALUE... | stall MS | drop | stats | quit."};
  std::string listen = "127.0.0.1:0", target;
  app.add_option("--listen", listen, "HOST:PORT to accept on (port 0: any free port)")->capture_default_str();
  app.add_option("--target", target, "HOST:PORT each accepted connection is forwarded to")->required();
  constexpr std::size_t n_flags = std::size(kLinkFlags);
  std::int64_t both[n_flags] = {}, up[n_flags] = {}, down[n_flags] = {};
  CLI::Option* up_opt[n_flags] = {};
  CLI::Option* down_opt[n_flags] = {};
  for (std::size_t i = 0; i < n_flags; ++i) {
    const LinkFlag& f = kLinkFlags[i];
    const std::string name = f.name;
    app.add_option("--" + name, both[i], std::string(f.help) + ", both directions")->check(CLI::Range(std::int64_t{0}, f.hi))->capture_default_str();
    up_opt[i] = app.add_option("--up-" + name, up[i], std::string(f.help) + ", client -> server only")->check(CLI::Range(std::int64_t{0}, f.hi));
    down_opt[i] =
        app.add_option("--down-" + name, down[i], std::string(f.help) + ", server -> client only")->check(CLI::Range(std::int64_t{0}, f.hi));
  }
  netem::Options o;
  app.add_option("--drop-after-ms", o.drop.after_ms, "Reset each connection this long after it was accepted (0: never)")
      ->check(CLI::Range(std::int64_t{0}, std::int64_t{1} << 40))
      ->capture_default_str();
  app.add_option("--drop-after-bytes", o.drop.after_bytes, "Reset each connection once it delivered this many bytes, both ways (0: never)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  app.add_option("--drop-per-s", o.drop.per_second, "Probability a second that a connection is reset (seeded)")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
  app.add_option("--seed", o.seed, "Seed of the jitter and drop draws")->capture_default_str();
  app.add_option("--max-held-bytes", o.max_held_bytes, "Bytes one direction of a connection may hold before it stops reading")
      ->check(CLI::Range(std::int64_t{1}, netem::kMaxHeldBytes))
      ->capture_default_str();
  bool exit_on_eof = false;
  app.add_flag("--exit-on-stdin-eof", exit_on_eof, "Stop when stdin closes (run by a parent process)");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }

  try {
    netem::parse_host_port(listen, "--listen", o.listen_host, o.listen_port);
    netem::parse_host_port(target, "--target", o.target_host, o.target_port);
  } catch (const std::invalid_argument& e) {
    std::cerr << "telearm-netem: " << e.what() << "\n";
    return 2;
  }
  for (std::size_t i = 0; i < n_flags; ++i) {
    o.up.*kLinkFlags[i].member = up_opt[i]->count() > 0 ? up[i] : both[i];
    o.down.*kLinkFlags[i].member = down_opt[i]->count() > 0 ? down[i] : both[i];
  }
  if (const auto e = netem::validate(o); !e.empty()) {
    std::cerr << "telearm-netem: " << e << "\n";
    return 2;
  }

  // SIGINT and SIGTERM blocked in every thread (the proxy's own inherits the mask) and taken by
  // sigwait below, so a stop never interrupts a socket call.
  sigset_t stop_signals;
  sigemptyset(&stop_signals);
  sigaddset(&stop_signals, SIGINT);
  sigaddset(&stop_signals, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &stop_signals, nullptr);
  signal(SIGPIPE, SIG_IGN);

  std::unique_ptr<netem::Proxy> proxy;
  try {
    proxy = std::make_unique<netem::Proxy>(o);
  } catch (const std::invalid_argument& e) {  // an option only the proxy can judge (the listen address)
    std::cerr << "telearm-netem: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {  // cannot listen, cannot resolve the target
    std::cerr << "telearm-netem: " << e.what() << "\n";
    return 1;
  }
  std::cout << "listening " << proxy->listen_address() << std::endl;

  // stdin is read by a thread of its own: it may be a pipe, a file or /dev/null, none of which
  // the io_context can wait on alike. It asks main to stop with the same signal a user would send.
  std::thread commands([&] {
    std::string line;
    while (std::getline(std::cin, line)) {
      const auto r = netem::run_line(*proxy, line);
      if (!r.error.empty()) std::cerr << "telearm-netem: " << r.error << std::endl;
      if (!r.out.empty()) std::cout << r.out << std::endl;
      if (r.quit) {
        kill(getpid(), SIGTERM);
        return;
      }
    }
    if (exit_on_eof) kill(getpid(), SIGTERM);
  });
  int sig = 0;
  sigwait(&stop_signals, &sig);
  proxy->stop();
  // The command thread may still sit in a read of stdin; nothing it holds needs cleaning up.
  commands.detach();
  std::cout.flush();
  std::cerr.flush();
  std::_Exit(0);
}
