// Feed-forward networks (affine layers with linear, relu, sigmoid or tanh activations).
//
// What:   a network loaded from Verisig DNN YAML or from inline JSON layers, evaluated on
//         Taylor models (for reachability) and on intervals (rigorous point/box evaluation).
// Sound:  an affine layer is one sdcp::affine_map (a dense Eigen product, its rounding bounded into
//         the remainders); activations go through sdcp::compose. With `symbolize` (the tight model), each neuron's linearisation
//         error becomes a fresh symbol, so downstream layers keep it as a linear dependence.
//         Order 1 over many symbols: the layers run over the inputs' directions (network.cpp).
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "sdcp/interval.hpp"
#include "sdcp/taylor_model.hpp"

namespace sdcp {

enum class Activation { linear, relu, sigmoid, tanh };
Activation activation_from_name(const std::string& name);  // throws std::invalid_argument
const char* name_of(Activation a);

struct Layer {
  std::vector<std::vector<double>> weights;  // out x in
  std::vector<double> biases;                // out
  Activation activation = Activation::linear;
};

// Evaluation settings for Taylor models: the order, and (tight model) a source of fresh symbols
// for turning nonlinear remainders into symbols; new_symbol is empty in the Verisig model.
struct TMContext {
  int order = 1;
  NeuronSlope slope = NeuronSlope::min_range;
  std::function<std::uint32_t()> new_symbol;
  // Order 1: run a network over its inputs' directions when they have many symbols (network.cpp;
  // the same enclosure up to rounding, much less work). False: layer by layer over all symbols.
  bool project_inputs = true;
  // Turn t's remainder into a fresh symbol when the model asks for it.
  void symbolize(TaylorModel& t) const {
    if (new_symbol && t.remainder().width() > 0) t.symbolize_remainder(new_symbol());
  }
};

class Network {
 public:
  Network() = default;
  // Checks the shapes; throws std::invalid_argument naming the layer.
  explicit Network(std::vector<Layer> layers);
  // Verisig DNN YAML text (activations / offsets / weights keyed by layer 1..L).
  static Network from_verisig_yaml(const std::string& text);
  // POLAR's network text (its `nn_*` / `.polar` files): inputs, outputs, the hidden layer count,
  // each hidden layer's size, one activation per layer (hidden and output), then per layer and
  // neuron its weights and bias, then the output offset and scale: u = (y - offset) * scale. A
  // post-processing other than offset 0, scale 1 becomes a last linear layer (scale, -offset scale).
  static Network from_polar_text(const std::string& text);

  std::size_t inputs() const { return layers_.front().weights.front().size(); }
  std::size_t outputs() const { return layers_.back().biases.size(); }
  const std::vector<Layer>& layers() const { return layers_; }

  std::vector<TaylorModel> propagate(const std::vector<TaylorModel>& in, const TMContext& ctx) const;
  std::vector<Interval> propagate(const std::vector<Interval>& in) const;
  std::vector<double> evaluate(const std::vector<double>& in) const;  // plain floating point

 private:
  std::vector<Layer> layers_;
  std::vector<Eigen::MatrixXd> weights_;  // layers_[l].weights as a dense matrix, for affine_map
};

}  // namespace sdcp
