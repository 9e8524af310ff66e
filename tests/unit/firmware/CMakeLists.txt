# tests/unit/firmware: see tests/CMakeLists.txt for the labels.
