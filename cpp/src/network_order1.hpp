// Order-1 networks over many symbols, on dense rows (private to cpp/src; used by network.cpp).
#pragma once

#include <optional>
#include <vector>

#include <Eigen/Core>

#include "sdcp/network.hpp"

namespace sdcp {

Elementary elementary_of(Activation a);  // relu, sigmoid, tanh (network.cpp)

// The network on inputs that are affine in the branch's symbols (no higher terms, finite), run over
// the inputs' directions (network_order1.cpp); nullopt when the inputs do not qualify (then the
// layer-by-layer evaluation runs). The same enclosure as that evaluation, up to rounding.
std::optional<std::vector<TaylorModel>> propagate_order1(const std::vector<Layer>& layers,
                                                         const std::vector<Eigen::MatrixXd>& weights,
                                                         const std::vector<TaylorModel>& in, const TMContext& ctx);

}  // namespace sdcp
