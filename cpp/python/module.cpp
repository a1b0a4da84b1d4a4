// sdcp._core: wires the binding files together; each binds one C++ concept.
#include <pybind11/pybind11.h>

namespace py = pybind11;

void bind_interval(py::module_& m);
void bind_reach(py::module_& m);

PYBIND11_MODULE(_core, m) {
  m.doc() = "sdcp C++ core: rigorous intervals, Taylor models and reachability (thin bindings).";
  bind_interval(m);
  bind_reach(m);
}
