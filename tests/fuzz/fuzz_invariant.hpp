// INVARIANT(cond, ...): the fuzz targets' always-on check. Prints what broke and aborts, which
// libFuzzer reports as a crash and saves the input that caused it.
#ifndef TELEARM_TESTS_FUZZ_FUZZ_INVARIANT_HPP
#define TELEARM_TESTS_FUZZ_FUZZ_INVARIANT_HPP

#include <cstdio>
#include <cstdlib>

#define INVARIANT(cond, ...)                                                     \
  do {                                                                           \
    if (!(cond)) {                                                               \
      std::fprintf(stderr, "INVARIANT violated at %s:%d: %s\n  ", __FILE__, __LINE__, #cond); \
      std::fprintf(stderr, __VA_ARGS__);                                         \
      std::fprintf(stderr, "\n");                                                \
      std::abort();                                                              \
    }                                                                            \
  } while (0)

#endif
