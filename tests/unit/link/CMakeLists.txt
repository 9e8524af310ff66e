# tests/unit/link: see tests/CMakeLists.txt for the labels.
