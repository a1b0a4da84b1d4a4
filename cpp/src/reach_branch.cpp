// Boxes of a branch and symbol ids (reach_engine.hpp).
#include "reach_engine.hpp"

#include <cmath>

namespace sdcp::engine {

using rounding::sub_up;

std::uint64_t symbol_id(long step, std::uint64_t tag, std::uint64_t seq) {
  if (seq >= (1u << 24)) throw std::runtime_error("more than 2^24 symbols created by one update item");
  return (static_cast<std::uint64_t>(step + 1) << 40) | (tag << 24) | seq;
}

std::optional<Interval> value_box(const Branch& b, std::size_t v) {
  const Interval r = b.values[v].range();
  if (!overlaps(r, b.known[v])) return std::nullopt;
  return intersect(r, b.known[v]);
}

std::optional<std::vector<Interval>> box_of(const Branch& b, std::size_t n) {
  std::vector<Interval> box;
  box.reserve(n);
  for (std::size_t i = 0; i < n; ++i) {
    const auto x = value_box(b, i);
    if (!x) return std::nullopt;
    box.push_back(*x);
  }
  return box;
}

std::pair<double, double> center_radius(const Interval& x) {
  const double c = x.mid();
  return {c, std::fmax(sub_up(x.hi(), c), sub_up(c, x.lo()))};
}

}  // namespace sdcp::engine
