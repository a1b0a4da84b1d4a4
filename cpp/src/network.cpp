// Feed-forward networks: shapes, Verisig YAML loading, propagation.
#include "sdcp/network.hpp"

#include "network_order1.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <map>
#include <set>
#include <sstream>
#include <stdexcept>

namespace sdcp {

Activation activation_from_name(const std::string& name) {
  std::string n;
  for (char c : name) n += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  if (n == "linear" || n == "identity" || n == "affine") return Activation::linear;
  if (n == "relu") return Activation::relu;
  if (n == "sigmoid") return Activation::sigmoid;
  if (n == "tanh") return Activation::tanh;
  throw std::invalid_argument("unknown activation '" + name + "' (linear, relu, sigmoid, tanh)");
}

const char* name_of(Activation a) {
  switch (a) {
    case Activation::linear: return "linear";
    case Activation::relu: return "relu";
    case Activation::sigmoid: return "sigmoid";
    case Activation::tanh: return "tanh";
  }
  return "?";
}

Network::Network(std::vector<Layer> layers) : layers_(std::move(layers)) {
  if (layers_.empty()) throw std::invalid_argument("network has no layers");
  std::size_t width = 0;
  for (std::size_t l = 0; l < layers_.size(); ++l) {
    const Layer& L = layers_[l];
    const std::string at = "layer " + std::to_string(l + 1) + ": ";
    if (L.weights.empty()) throw std::invalid_argument(at + "weights are empty");
    if (L.biases.size() != L.weights.size())
      throw std::invalid_argument(at + "biases has " + std::to_string(L.biases.size()) + " entries, weights has " +
                                  std::to_string(L.weights.size()) + " rows");
    const std::size_t in = L.weights.front().size();
    if (in == 0) throw std::invalid_argument(at + "weights rows are empty");
    for (const auto& row : L.weights) {
      if (row.size() != in) throw std::invalid_argument(at + "weights rows have different lengths");
      for (double w : row) if (!std::isfinite(w)) throw std::invalid_argument(at + "weights contain a non-finite value");
    }
    for (double b : L.biases) if (!std::isfinite(b)) throw std::invalid_argument(at + "biases contain a non-finite value");
    if (l > 0 && in != width)
      throw std::invalid_argument(at + "expects " + std::to_string(in) + " inputs, previous layer gives " + std::to_string(width));
    width = L.weights.size();
  }
  for (const Layer& L : layers_) {
    Eigen::MatrixXd w(L.weights.size(), L.weights.front().size());
    for (Eigen::Index i = 0; i < w.rows(); ++i)
      for (Eigen::Index j = 0; j < w.cols(); ++j) w(i, j) = L.weights[static_cast<std::size_t>(i)][static_cast<std::size_t>(j)];
    weights_.push_back(std::move(w));
  }
}

namespace {
// A number as JSON writes it (-?(0|[1-9]d*)(.d+)?([eE][+-]?d+)?). Python's YAML 1.1 reader takes
// `010` as octal 8 and `1:30` as sexagesimal; refusing every other form means one reading everywhere.
bool json_number_syntax(const std::string& s) {
  std::size_t i = 0;
  auto digits = [&] {
    const std::size_t a = i;
    while (i < s.size() && std::isdigit(static_cast<unsigned char>(s[i]))) ++i;
    return i > a;
  };
  if (i < s.size() && s[i] == '-') ++i;
  if (i < s.size() && s[i] == '0') ++i;
  else if (!digits()) return false;
  if (i < s.size() && s[i] == '.') {
    ++i;
    if (!digits()) return false;
  }
  if (i < s.size() && (s[i] == 'e' || s[i] == 'E')) {
    ++i;
    if (i < s.size() && (s[i] == '+' || s[i] == '-')) ++i;
    if (!digits()) return false;
  }
  return i == s.size();
}
double parse_number(const std::string& s, int line) {
  const std::string t = s.substr(0, s.find_last_not_of(" \t\r") + 1);
  const double v = json_number_syntax(t) ? std::strtod(t.c_str(), nullptr) : std::nan("");
  if (!std::isfinite(v))
    throw std::invalid_argument("line " + std::to_string(line) + ": expected a finite decimal number like -0.25 or 1e-3 (no leading zeros, hex, .inf or 1:30), got '" + s + "'");
  return v;
}
std::string trim(const std::string& s) {
  std::size_t a = 0, b = s.size();
  while (a < b && std::isspace(static_cast<unsigned char>(s[a]))) ++a;
  while (b > a && std::isspace(static_cast<unsigned char>(s[b - 1]))) --b;
  return s.substr(a, b - a);
}
std::vector<double> parse_flow_list(const std::string& s, int line) {
  // "[a, b, c]"
  if (s.size() < 2 || s.front() != '[' || s.back() != ']') throw std::invalid_argument("line " + std::to_string(line) + ": expected [..]");
  std::vector<double> out;
  std::stringstream ss(s.substr(1, s.size() - 2));
  std::string item;
  while (std::getline(ss, item, ',')) if (!trim(item).empty()) out.push_back(parse_number(trim(item), line));
  return out;
}
}  // namespace

// The subset of YAML that Verisig writes: three top-level maps keyed by layer number, values a
// scalar (activation), a block list of numbers (offsets) or a block list of block lists (weights);
// flow lists [a, b] are accepted too.
Network Network::from_verisig_yaml(const std::string& text) {
  std::map<int, std::string> acts;
  std::map<int, std::vector<double>> offsets;
  std::map<int, std::vector<std::vector<double>>> weights;
  std::string section;
  int layer = -1;
  // A repeated key is refused, as Python's reader does (a typo must not change the network).
  std::set<std::string> sections;
  std::set<std::pair<std::string, int>> keys;
  std::istringstream in(text);
  std::string raw;
  int line = 0;
  while (std::getline(in, raw)) {
    ++line;
    const auto hash = raw.find('#');
    if (hash != std::string::npos) raw = raw.substr(0, hash);
    const std::string t = trim(raw);
    if (t.empty()) continue;
    const bool top = !std::isspace(static_cast<unsigned char>(raw[0]));
    const std::string at = "line " + std::to_string(line) + ": ";
    if (top) {
      if (t.back() != ':') throw std::invalid_argument(at + "expected 'activations:', 'offsets:' or 'weights:'");
      section = t.substr(0, t.size() - 1);
      if (section != "activations" && section != "offsets" && section != "weights")
        throw std::invalid_argument(at + "unknown section '" + section + "'");
      if (!sections.insert(section).second) throw std::invalid_argument(at + "duplicate key '" + section + "'");
      layer = -1;
      continue;
    }
    if (t[0] != '-') {
      const auto colon = t.find(':');
      if (colon == std::string::npos) throw std::invalid_argument(at + "expected 'N:' (a layer number)");
      const double key = parse_number(t.substr(0, colon), line);
      if (!(key >= 0 && key <= 1e6 && std::nearbyint(key) == key)) throw std::invalid_argument(at + "a layer number must be an integer");
      layer = static_cast<int>(key);
      if (!keys.emplace(section, layer).second)
        throw std::invalid_argument(at + "duplicate key " + std::to_string(layer) + " in '" + section + "'");
      const std::string value = trim(t.substr(colon + 1));
      if (section == "activations") {
        if (value.empty()) throw std::invalid_argument(at + "activation name missing");
        acts[layer] = value;
      } else if (!value.empty()) {
        if (section == "offsets") offsets[layer] = parse_flow_list(value, line);
        else throw std::invalid_argument(at + "inline weights are not supported; use block lists");
      } else if (section == "weights") {
        weights[layer];
      } else {
        offsets[layer];
      }
      continue;
    }
    if (layer < 0 || section == "activations") throw std::invalid_argument(at + "list item outside a layer");
    std::string item = trim(t.substr(1));
    if (section == "offsets") {
      offsets[layer].push_back(parse_number(item, line));
    } else if (item.size() > 1 && item[0] == '-' && std::isspace(static_cast<unsigned char>(item[1]))) {  // "- - x": a new row
      weights[layer].push_back({parse_number(trim(item.substr(1)), line)});
    } else if (!item.empty() && item[0] == '[') {  // "- [a, b]": a whole row
      weights[layer].push_back(parse_flow_list(item, line));
    } else {
      if (weights[layer].empty()) throw std::invalid_argument(at + "weights row continuation before any row");
      weights[layer].back().push_back(parse_number(item, line));
    }
  }
  if (weights.empty()) throw std::invalid_argument("no 'weights' section");
  std::vector<Layer> layers;
  int expect = 1;
  for (const auto& [l, w] : weights) {
    if (l != expect) throw std::invalid_argument("weights: layers must be numbered 1..L, missing " + std::to_string(expect));
    ++expect;
    Layer L;
    L.weights = w;
    if (!offsets.count(l)) throw std::invalid_argument("offsets: layer " + std::to_string(l) + " missing");
    L.biases = offsets[l];
    if (!acts.count(l)) throw std::invalid_argument("activations: layer " + std::to_string(l) + " missing");
    L.activation = activation_from_name(acts[l]);
    layers.push_back(std::move(L));
  }
  return Network(std::move(layers));
}

Network Network::from_polar_text(const std::string& text) {
  std::istringstream in(text);
  std::vector<std::string> tokens;
  for (std::string t; in >> t;) tokens.push_back(t);
  std::size_t at = 0;
  auto next = [&](const char* what) -> const std::string& {
    if (at >= tokens.size()) throw std::invalid_argument(std::string("ends early: expected ") + what + " (token " + std::to_string(at + 1) + ")");
    return tokens[at++];
  };
  auto number = [&](const char* what) {
    const std::string& t = next(what);
    try {
      return parse_number(t, 0);
    } catch (const std::invalid_argument&) {
      throw std::invalid_argument(std::string(what) + ": token " + std::to_string(at) + " '" + t + "' is not a finite decimal number");
    }
  };
  auto count = [&](const char* what, double lo, double hi) {
    const double v = number(what);
    if (!(v >= lo && v <= hi && std::nearbyint(v) == v))
      throw std::invalid_argument(std::string(what) + " must be an integer in [" + std::to_string(static_cast<long>(lo)) + ", " +
                                  std::to_string(static_cast<long>(hi)) + "], got '" + tokens[at - 1] + "'");
    return static_cast<std::size_t>(v);
  };
  const std::size_t inputs = count("the input count", 1, 1e5), outputs = count("the output count", 1, 1e5);
  const std::size_t hidden = count("the hidden layer count", 0, 1000);
  std::vector<std::size_t> sizes{inputs};
  for (std::size_t l = 0; l < hidden; ++l) sizes.push_back(count("a hidden layer size", 1, 1e5));
  sizes.push_back(outputs);
  std::vector<Layer> layers(hidden + 1);
  for (Layer& L : layers) L.activation = activation_from_name(next("an activation"));
  double needed = 2;  // offset, scale
  for (std::size_t l = 0; l + 1 < sizes.size(); ++l) needed += static_cast<double>(sizes[l] + 1) * static_cast<double>(sizes[l + 1]);
  if (needed != static_cast<double>(tokens.size() - at))  // before any allocation: the counts may be huge
    throw std::invalid_argument("the counts need " + std::to_string(static_cast<long long>(needed)) + " more numbers (weights, biases, offset, scale), the file has " +
                                std::to_string(tokens.size() - at));
  for (std::size_t l = 0; l < layers.size(); ++l) {
    Layer& L = layers[l];
    for (std::size_t r = 0; r < sizes[l + 1]; ++r) {
      std::vector<double> row;
      for (std::size_t c = 0; c < sizes[l]; ++c) row.push_back(number("a weight"));
      L.weights.push_back(std::move(row));
      L.biases.push_back(number("a bias"));
    }
  }
  const double offset = number("the output offset"), scale = number("the output scale");
  if (offset != 0.0 || scale != 1.0) {
    Layer post;
    post.activation = Activation::linear;
    for (std::size_t r = 0; r < outputs; ++r) {
      post.weights.emplace_back(outputs, 0.0);
      post.weights.back()[r] = scale;
      post.biases.push_back(-offset * scale);
    }
    layers.push_back(std::move(post));
  }
  return Network(std::move(layers));
}

Elementary elementary_of(Activation a) {
  switch (a) {
    case Activation::relu: return Elementary::relu;
    case Activation::sigmoid: return Elementary::sigmoid;
    default: return Elementary::tanh;
  }
}

std::vector<TaylorModel> Network::propagate(const std::vector<TaylorModel>& in, const TMContext& ctx) const {
  if (in.size() != inputs()) throw std::invalid_argument("network called with " + std::to_string(in.size()) + " inputs");
  if (ctx.order == 1 && ctx.project_inputs) {
    if (auto out = propagate_order1(layers_, weights_, in, ctx)) return std::move(*out);
  }
  // The layers' models live in per-thread buffers that keep their capacity between calls.
  thread_local std::vector<TaylorModel> a, next;
  const std::vector<TaylorModel>* x = &in;
  for (std::size_t l = 0; l < layers_.size(); ++l) {
    const Layer& L = layers_[l];
    affine_map(weights_[l], L.biases, *x, next);
    if (L.activation != Activation::linear) {
      for (TaylorModel& z : next) {
        z = compose(elementary_of(L.activation), std::move(z), ctx.order, ctx.slope);
        ctx.symbolize(z);
      }
    }
    std::swap(a, next);
    x = &a;
  }
  return std::vector<TaylorModel>(a.begin(), a.end());
}

std::vector<Interval> Network::propagate(const std::vector<Interval>& in) const {
  if (in.size() != inputs()) throw std::invalid_argument("network called with " + std::to_string(in.size()) + " inputs");
  std::vector<Interval> a = in;
  for (const Layer& L : layers_) {
    std::vector<Interval> next(L.biases.size());
    for (std::size_t i = 0; i < next.size(); ++i) {
      Interval z(L.biases[i]);
      for (std::size_t j = 0; j < a.size(); ++j) z += Interval(L.weights[i][j]) * a[j];
      next[i] = L.activation == Activation::linear ? z : apply(elementary_of(L.activation), z);
    }
    a = std::move(next);
  }
  return a;
}

std::vector<double> Network::evaluate(const std::vector<double>& in) const {
  std::vector<double> a = in;
  for (const Layer& L : layers_) {
    std::vector<double> next(L.biases.size());
    for (std::size_t i = 0; i < next.size(); ++i) {
      double z = L.biases[i];
      for (std::size_t j = 0; j < a.size(); ++j) z += L.weights[i][j] * a[j];
      switch (L.activation) {
        case Activation::linear: break;
        case Activation::relu: z = std::fmax(0.0, z); break;
        case Activation::sigmoid: z = 1.0 / (1.0 + std::exp(-z)); break;
        case Activation::tanh: z = std::tanh(z); break;
      }
      next[i] = z;
    }
    a = std::move(next);
  }
  return a;
}

}  // namespace sdcp
