// The one source of telearm_test_pch (tests/CMakeLists.txt): the target exists to build the
// precompiled header every telearm_test binary reuses.
