// Random dense networks for the engine's tests (shared by the test files).
#pragma once

#include <array>
#include <random>
#include <vector>

#include "sdcp/network.hpp"

namespace sdcp::testing {

// 2 inputs -> hidden -> hidden -> `outputs`, the three layers' activations as given, N(0, 1)
// weights, biases N(0, 0.3^2).
inline Network random_network(std::mt19937_64& rng,
                              std::array<Activation, 3> acts = {Activation::sigmoid, Activation::relu, Activation::tanh},
                              std::size_t outputs = 1, std::size_t hidden = 8) {
  std::normal_distribution<double> g(0.0, 1.0);
  std::vector<Layer> layers;
  const std::size_t widths[] = {2, hidden, hidden, outputs};
  for (int l = 0; l < 3; ++l) {
    Layer L;
    L.activation = acts[l];
    for (std::size_t o = 0; o < widths[l + 1]; ++o) {
      std::vector<double> row;
      for (std::size_t i = 0; i < widths[l]; ++i) row.push_back(g(rng));
      L.weights.push_back(row);
      L.biases.push_back(0.3 * g(rng));
    }
    layers.push_back(L);
  }
  return Network(layers);
}

}  // namespace sdcp::testing
