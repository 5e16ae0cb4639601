// options.h - "--name value" command lines for the small examples (header-only, part of tbx_common).
// Every option takes one value; an option named "" takes one bare argument (not starting with '-',
// e.g. a scene file) instead; --help prints the usage. An unknown option, a stray argument, a
// missing value or a value that is not a number where one is expected is reported with the usage,
// and the example exits with 2.
#pragma once

#include <cstdio>
#include <cstdlib>
#include <initializer_list>
#include <string>

namespace tbx
{

/// One option: its name ("--width", or "" for the bare argument) and where its value goes.
struct Option
{
	const char* name;
	enum Kind { INT, DOUBLE, STRING } kind;
	void* target;
	Option( const char* n, int* t ) : name( n ), kind( INT ), target( t ) {}
	Option( const char* n, double* t ) : name( n ), kind( DOUBLE ), target( t ) {}
	Option( const char* n, std::string* t ) : name( n ), kind( STRING ), target( t ) {}
};

/// Reads argv into the options' targets. Returns -1 to go on, or the exit code for main: 0 after
/// --help (usage printed to stdout), 2 after a bad command line (reason and usage on stderr).
inline int ParseOptions( int argc, char** argv, std::initializer_list<Option> options, const char* usage )
{
	bool bareTaken = false;
	for (int i = 1; i < argc; i++)
	{
		const std::string a = argv[i];
		if (a == "--help" || a == "-h") { std::printf( "%s", usage ); return 0; }
		const bool bare = a.empty() || a[0] != '-';
		const Option* found = nullptr;
		for (const Option& o : options) if (bare ? !*o.name && !bareTaken : a == o.name) found = &o;
		const char* why = !found ? ( bare ? "unexpected argument" : "unknown option" ) : !bare && i + 1 >= argc ? "missing value for" : nullptr;
		if (!why)
		{
			bareTaken |= bare;
			const char* v = bare ? argv[i] : argv[++i];
			char* end = nullptr;
			if (found->kind == Option::INT) *(int*)found->target = (int)std::strtol( v, &end, 10 );
			else if (found->kind == Option::DOUBLE) *(double*)found->target = std::strtod( v, &end );
			else *(std::string*)found->target = v;
			if (end && ( end == v || *end )) why = "not a number:";
		}
		if (why)
		{
			std::fprintf( stderr, "%s: %s %s\n%s", argv[0], why, argv[i], usage );
			return 2;
		}
	}
	return -1;
}

} // namespace tbx
