// Order-1 enclosures of the sigmoid and tanh neurons (private to cpp/src; used by compose).
#pragma once

#include "sdcp/interval.hpp"
#include "sdcp/taylor_model.hpp"

namespace sdcp {

// f(x) lies in slope * x + rest for every x in [l, u] (f = sigmoid, tanh or relu, l <= u finite).
// Slope 1 with rest 0 is the identity (relu on x >= 0), slope 0 a constant.
struct LinearEnclosure {
  double slope;
  Interval rest;
};

LinearEnclosure linearise(Elementary f, double l, double u, NeuronSlope slope);

}  // namespace sdcp
