// Binding of sdcp::Interval and its elementary functions (conversions only).
#include <pybind11/numpy.h>
#include <pybind11/operators.h>
#include <pybind11/pybind11.h>

#include <string>

#include "sdcp/interval.hpp"

namespace py = pybind11;
using sdcp::Interval;

namespace {
using UnaryFn = Interval (*)(const Interval&);

UnaryFn function_by_name(const std::string& name) {
  if (name == "exp") return sdcp::exp;
  if (name == "log") return sdcp::log;
  if (name == "sin") return sdcp::sin;
  if (name == "cos") return sdcp::cos;
  if (name == "tanh") return sdcp::tanh;
  if (name == "sigmoid") return sdcp::sigmoid;
  if (name == "reference_exp") return sdcp::reference::exp;
  if (name == "reference_sin") return sdcp::reference::sin;
  if (name == "reference_cos") return sdcp::reference::cos;
  if (name == "reference_tanh") return sdcp::reference::tanh;
  if (name == "reference_sigmoid") return sdcp::reference::sigmoid;
  if (name == "sqrt") return sdcp::sqrt;
  if (name == "sqr") return sdcp::sqr;
  throw py::value_error("unknown interval function '" + name + "'");
}

// Enclosures of f over each [lo[i], hi[i]], returned as (lo, hi) arrays.
py::tuple apply_batch(const std::string& name, py::array_t<double, py::array::c_style | py::array::forcecast> lo,
                      py::array_t<double, py::array::c_style | py::array::forcecast> hi) {
  const UnaryFn f = function_by_name(name);
  if (lo.ndim() != 1 || hi.ndim() != 1 || lo.shape(0) != hi.shape(0)) {
    throw py::value_error("lo and hi must be 1-d arrays of the same length");
  }
  const auto n = lo.shape(0);
  py::array_t<double> out_lo(n), out_hi(n);
  auto l = lo.unchecked<1>();
  auto h = hi.unchecked<1>();
  auto ol = out_lo.mutable_unchecked<1>();
  auto oh = out_hi.mutable_unchecked<1>();
  for (py::ssize_t i = 0; i < n; ++i) {
    const Interval y = f(Interval(l(i), h(i)));
    ol(i) = y.lo();
    oh(i) = y.hi();
  }
  return py::make_tuple(out_lo, out_hi);
}
}  // namespace

void bind_interval(py::module_& m) {
  py::register_exception<std::domain_error>(m, "DomainError", PyExc_ValueError);
  py::class_<Interval>(m, "Interval")
      .def(py::init<double>(), py::arg("x"))
      .def(py::init<double, double>(), py::arg("lo"), py::arg("hi"))
      .def_property_readonly("lo", &Interval::lo)
      .def_property_readonly("hi", &Interval::hi)
      .def_property_readonly("width", &Interval::width)
      .def_property_readonly("mid", &Interval::mid)
      .def("contains", py::overload_cast<double>(&Interval::contains, py::const_), py::arg("x"))
      .def(py::self + py::self)
      .def(py::self - py::self)
      .def(py::self * py::self)
      .def(py::self / py::self)
      .def(py::self + double())
      .def(py::self - double())
      .def(py::self * double())
      .def(py::self / double())
      .def(double() + py::self)
      .def(double() - py::self)
      .def(double() * py::self)
      .def(double() / py::self)
      .def(-py::self)
      .def(py::self == py::self)
      .def("__pow__", [](const Interval& x, int n) { return sdcp::pow(x, n); }, py::arg("n"))
      .def("__repr__", [](const Interval& x) { return "Interval" + sdcp::to_string(x); })
      .def("__iter__", [](const Interval& x) { return py::iter(py::make_tuple(x.lo(), x.hi())); });
  m.def("exp", &sdcp::exp);
  m.def("log", &sdcp::log);
  m.def("sin", &sdcp::sin);
  m.def("cos", &sdcp::cos);
  m.def("tanh", &sdcp::tanh);
  m.def("sigmoid", &sdcp::sigmoid);
  m.def("sqrt", &sdcp::sqrt);
  m.def("sqr", &sdcp::sqr);
  m.def("pow", &sdcp::pow, py::arg("x"), py::arg("n"));
  m.def("hull", &sdcp::hull);
  m.def("interval_apply", &apply_batch, py::arg("function"), py::arg("lo"), py::arg("hi"),
        "Enclosure of a named function over each interval [lo[i], hi[i]]; returns (lo, hi) arrays.");
}
