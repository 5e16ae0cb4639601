// test_optimize.cpp - (being written)
#include "maint_checks.h"
TEST( Placeholder, Empty ) {}
