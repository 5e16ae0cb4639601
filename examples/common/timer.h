// timer.h - wall-clock timing for examples and benchmarks, and the date and load average that
// benchmark headings print. Header-only; part of tbx_common.
#pragma once

#include <chrono>
#include <ctime>
#include <fstream>
#include <string>

namespace tbx
{

/// Starts at construction; Reset() restarts. Monotonic (steady_clock).
struct Timer
{
	Timer() { Reset(); }
	void Reset() { start = std::chrono::steady_clock::now(); }
	double Seconds() const { return std::chrono::duration<double>( std::chrono::steady_clock::now() - start ).count(); }
	double Millis() const { return Seconds() * 1000.0; }
	std::chrono::steady_clock::time_point start;
};

/// The current date and time, "YYYY-MM-DD HH:MM UTC".
inline std::string UtcNow()
{
	char date[32];
	const std::time_t now = std::time( nullptr );
	std::strftime( date, sizeof( date ), "%Y-%m-%d %H:%M UTC", std::gmtime( &now ) );
	return date;
}

/// The 1-minute load average as /proc/loadavg gives it, or "n/a" where there is none.
inline std::string LoadAverage()
{
	std::ifstream f( "/proc/loadavg" );
	std::string a;
	return ( f >> a ) ? a : "n/a";
}

} // namespace tbx
