// The sdcp release this library was built from, written into every result it produces.
// CMake defines SDCP_VERSION (pyproject's version in a pip build, sdcp/__init__.py's otherwise);
// the fallback keeps the header usable from a build that does not pass it.
#pragma once

#ifndef SDCP_VERSION
#define SDCP_VERSION "unknown"
#endif

namespace sdcp {
inline constexpr const char* version = SDCP_VERSION;
}  // namespace sdcp
