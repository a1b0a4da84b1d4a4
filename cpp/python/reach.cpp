// Binding of the reachability engine (filled in with the engine).
#include <pybind11/pybind11.h>

namespace py = pybind11;

void bind_reach(py::module_&) {}
