# tests/fuzz: see tests/CMakeLists.txt for the labels.
