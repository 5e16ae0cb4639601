// window.h - the interactive voxel renderer: a GLFW window that shows the renderer's frames.
#pragma once

#include <string>

#include "render.h"

namespace voxel
{

/// Opens a window (when a display exists) and renders until it is closed: WASD / R F move, the mouse
/// (left button held) or the arrow keys turn; keys 1-5 pick the mode, N the noise (white / stratified /
/// blue), [ ] the glass IOR, - = the light intensity, C colour clamp, P cosine / uniform sampling;
/// the title shows the live Mrays/s. With maxFrames > 0 the window closes itself after that many frames,
/// saving the last frame as it appears on screen to screenshot when given (the Xvfb check).
/// Returns 0, or 1 with a message in error (no display, no window support in this build).
int RunWindow( const World& world, const Lighting& lighting, Settings settings, const BlueNoise* noise,
	CameraKey camera, int maxFrames, const std::string& screenshot, std::string& error );

} // namespace voxel
