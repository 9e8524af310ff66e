#include <gtest/gtest.h>
#include "netem_proxy.hpp"
TEST(Netem, Placeholder) {}
