// Feed-forward networks: shapes, Verisig YAML loading, propagation.
#include "sdcp/network.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <map>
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
      layer = -1;
      continue;
    }
    if (t[0] != '-') {
      const auto colon = t.find(':');
      if (colon == std::string::npos) throw std::invalid_argument(at + "expected 'N:' (a layer number)");
      layer = static_cast<int>(parse_number(t.substr(0, colon), line));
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

namespace {
Elementary elementary_of(Activation a) {
  switch (a) {
    case Activation::relu: return Elementary::relu;
    case Activation::sigmoid: return Elementary::sigmoid;
    default: return Elementary::tanh;
  }
}

// Order 1 over many symbols (the tight model: ~100 symbols, 2 inputs): the network runs on models
// over its inputs' directions instead of the branch's symbols. Input k is x_k = c_k + l_k . s + R_k
// (no higher terms); with N_k >= ||l_k||_1 a power of two, q_k = l_k . s / N_k lies in [-1, 1] and
// x_k = c_k + N_k q_k + R_k exactly. Every layer is affine in the q_k and the neuron symbols, so
// the layers are plain Taylor models over n_in + (neurons so far) symbols, sound on the whole box
// and so at the true points (q = L s / N). Only the range an activation is linearised over needs
// the dependence of the q_k on s: it is that of sum_k a_k q_k = (sum_k a_k / N_k l_k) . s (range()),
// the same as the range of the model over s. The outputs go back to s (to_symbols); the neuron
// symbols get fresh branch symbols in creation order, as the layer-by-layer evaluation makes them.
class InputBasis {
 public:
  // False when the inputs do not qualify (then the plain evaluation runs).
  bool build(const std::vector<TaylorModel>& in) {
    n_ = in.size();
    span_ = 0;
    for (const TaylorModel& t : in) {
      if (!t.high().empty() || !std::isfinite(t.constant()) || !t.remainder().is_finite()) return false;
      span_ = std::max(span_, t.linear().size());
    }
    if (span_ <= n_) return false;  // no gain
    l_.assign(n_ * span_, 0.0);
    inv_.resize(n_);
    for (std::size_t k = 0; k < n_; ++k) {
      const std::vector<double>& lin = in[k].linear();
      double norm = 0.0;
      for (std::size_t j = 0; j < lin.size(); ++j) {
        l_[k * span_ + j] = lin[j];
        norm += std::fabs(lin[j]);
      }
      norm = inflate_sum(norm, lin.size());
      if (!(norm <= 0x1p60)) return false;  // N_k and 1 / N_k stay exact powers of two within [2^-60, 2^60]
      int e = 0;
      std::frexp(std::fmax(norm, 0x1p-60), &e);  // norm < 2^e
      inv_[k] = std::ldexp(1.0, -e);
      models_.resize(n_);
      models_[k] = TaylorModel::symbol(static_cast<std::uint32_t>(k), in[k].constant(), std::ldexp(1.0, e));
      models_[k].add_to_remainder(in[k].remainder());
    }
    v_.resize(span_);
    return true;
  }
  const std::vector<TaylorModel>& inputs() const { return models_; }

  // Range of t (a model over q_0..q_{n-1}, then neuron symbols; no higher terms) at the true points:
  // c + [-rad, rad] + R with rad >= ||v||_1 + sum |neuron coefficients|, v = sum_k (a_k / N_k) l_k.
  // v_j is computed with error <= g_n sum_k |a_k / N_k| |l_kj| (g_n <= (n + 1) 2^-53 for a dot product
  // of n terms in any order), so sum_j |err_j| <= g_n sum_k |a_k| (||l_k||_1 <= N_k); a_k / N_k is
  // exact but for underflow (< 2^-1074 each, times N_k <= 2^60), covered with the products' own
  // underflows by 2^-1000.
  Interval range(const TaylorModel& t) {
    const double a = directions(t);
    const std::vector<double>& lin = t.linear();
    double rest = 0.0;
    for (std::size_t j = n_; j < lin.size(); ++j) rest += std::fabs(lin[j]);
    double rad = inflate_sum(view().cwiseAbs().sum(), span_);
    rad = rounding::add_up(rad, rounding::add_up(error_bound(a), inflate_sum(rest, lin.size())));
    return Interval(rounding::sub_down(t.constant(), rad), rounding::add_up(t.constant(), rad)) + t.remainder();
  }

  // t over the branch's symbols: v . s + (neuron coefficient m) s_{symbols[m]}, v's rounding (as in
  // range()) in the remainder.
  TaylorModel to_symbols(const TaylorModel& t, const std::vector<std::uint32_t>& symbols) {
    const double a = directions(t);
    const std::vector<double>& lin = t.linear();
    std::size_t size = span_;
    for (std::uint32_t j : symbols) size = std::max<std::size_t>(size, j + 1);
    std::vector<double> out(v_.begin(), v_.end());
    out.resize(size, 0.0);
    for (std::size_t m = 0; m + n_ < lin.size(); ++m) out[symbols.at(m)] = lin[m + n_];
    const Interval err = Interval::symmetric(error_bound(a));
    return TaylorModel::affine(t.constant(), std::move(out), t.remainder() + err);
  }

 private:
  Eigen::Map<Eigen::ArrayXd> view() { return Eigen::Map<Eigen::ArrayXd>(v_.data(), static_cast<Eigen::Index>(span_)); }
  // v = sum_k (a_k / N_k) l_k into v_; returns an upper bound of sum_k |a_k|.
  double directions(const TaylorModel& t) {
    auto v = view();
    v.setZero();
    double a = 0.0;
    for (std::size_t k = 0; k < n_; ++k) {
      const double ak = t.linear(static_cast<std::uint32_t>(k));
      if (ak == 0.0) continue;
      a += std::fabs(ak);
      v += (ak * inv_[k]) * Eigen::Map<const Eigen::ArrayXd>(l_.data() + k * span_, static_cast<Eigen::Index>(span_));
    }
    return inflate_sum(a, n_);
  }
  double error_bound(double a) const {
    return rounding::add_up(rounding::mul_up(a, static_cast<double>(n_ + 1) * 0x1p-52), 0x1p-1000);
  }

  std::size_t n_ = 0, span_ = 0;
  std::vector<double> l_, inv_, v_;  // l_: the inputs' linear parts, n_ rows of span_
  std::vector<TaylorModel> models_;
};
}  // namespace

std::vector<TaylorModel> Network::propagate(const std::vector<TaylorModel>& in, const TMContext& ctx) const {
  if (in.size() != inputs()) throw std::invalid_argument("network called with " + std::to_string(in.size()) + " inputs");
  // The layers' models live in per-thread buffers that keep their capacity between calls (a call
  // is a closed-loop step, so warm steps allocate only the returned outputs).
  thread_local std::vector<TaylorModel> a, next;
  thread_local InputBasis basis;
  const bool projected = ctx.order == 1 && ctx.project_inputs && basis.build(in);
  std::uint32_t local = static_cast<std::uint32_t>(in.size());  // next neuron symbol (projected)
  const std::vector<TaylorModel>* x = projected ? &basis.inputs() : &in;
  for (std::size_t l = 0; l < layers_.size(); ++l) {
    const Layer& L = layers_[l];
    affine_map(weights_[l], L.biases, *x, next);
    if (L.activation != Activation::linear) {
      for (TaylorModel& z : next) {
        if (!projected) {
          z = compose(elementary_of(L.activation), std::move(z), ctx.order, ctx.slope);
          ctx.symbolize(z);
          continue;
        }
        const Interval r = basis.range(z);
        z = compose(elementary_of(L.activation), std::move(z), ctx.order, r, ctx.slope);
        if (ctx.new_symbol && z.remainder().width() > 0) z.symbolize_remainder(local++);
      }
    }
    std::swap(a, next);
    x = &a;
  }
  if (!projected) return std::vector<TaylorModel>(a.begin(), a.end());
  std::vector<std::uint32_t> symbols;
  for (std::uint32_t m = static_cast<std::uint32_t>(in.size()); m < local; ++m) symbols.push_back(ctx.new_symbol());
  std::vector<TaylorModel> out;
  for (const TaylorModel& t : a) out.push_back(basis.to_symbols(t, symbols));
  return out;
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
