# tests/integration: see tests/CMakeLists.txt for the labels.
