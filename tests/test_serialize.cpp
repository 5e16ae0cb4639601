// test_serialize.cpp - (being written)
#include "maint_checks.h"
TEST( Placeholder, Empty ) {}
