// Strict JSON reading: an nlohmann SAX handler that builds the document (see json_reader.hpp).
#include "sdcp/json_reader.hpp"

#include <cstdio>
#include <map>
#include <stdexcept>
#include <vector>

namespace sdcp {

namespace {
using json = nlohmann::json;

class StrictBuilder {
 public:
  StrictBuilder(json& root, std::size_t max_depth) : root_(root), max_depth_(max_depth) {}

  bool null() { return value(nullptr); }
  bool boolean(bool v) { return value(v); }
  bool number_integer(json::number_integer_t v) { return value(v); }
  bool number_unsigned(json::number_unsigned_t v) { return value(v); }
  bool number_float(json::number_float_t v, const std::string& text) {
    value(v);
    texts_.emplace_back(pointer(), text);
    return true;
  }
  bool string(std::string& v) { return value(v); }
  bool binary(json::binary_t&) { throw std::invalid_argument("binary values are not JSON"); }
  bool start_object(std::size_t) { return open(json::object()); }
  bool start_array(std::size_t) { return open(json::array()); }
  bool end_object() { return close(); }
  bool end_array() { return close(); }
  bool key(std::string& k) {
    json& obj = *stack_.back();
    if (obj.contains(k)) throw std::invalid_argument("duplicate key \"" + k + "\" in the object at " + where());
    key_ = k;
    return true;
  }
  bool parse_error(std::size_t, const std::string&, const nlohmann::detail::exception& e) {
    throw std::invalid_argument(e.what());
  }

  std::vector<std::pair<std::string, std::string>> texts_;  // JSON pointer -> decimal text

 private:
  // Inserts v where the parser is (the root, the next array element or the current key).
  template <class V>
  bool value(V&& v) {
    place(json(std::forward<V>(v)));
    return true;
  }
  json* place(json v) {
    if (stack_.empty()) {
      root_ = std::move(v);
      return &root_;
    }
    json& parent = *stack_.back();
    if (parent.is_array()) {
      tokens_.back() = std::to_string(parent.size());
      parent.push_back(std::move(v));
      return &parent.back();
    }
    tokens_.back() = key_;
    return &(parent[key_] = std::move(v));
  }
  bool open(json container) {
    if (stack_.size() >= max_depth_) throw std::invalid_argument("JSON nested deeper than " + std::to_string(max_depth_) + " levels");
    json* node = place(std::move(container));
    stack_.push_back(node);  // valid: the parent does not grow until this node is closed
    tokens_.emplace_back();
    return true;
  }
  bool close() {
    stack_.pop_back();
    tokens_.pop_back();
    return true;
  }
  std::string pointer() const {  // RFC 6901 pointer of the value just placed
    std::string p;
    for (const std::string& t : tokens_) {
      p += '/';
      for (char c : t) p += c == '~' ? std::string("~0") : c == '/' ? std::string("~1") : std::string(1, c);
    }
    return p;
  }
  std::string where() const { return pointer().empty() ? "the top level" : "'" + pointer() + "'"; }

  json& root_;
  std::size_t max_depth_;
  std::vector<json*> stack_;
  std::vector<std::string> tokens_;
  std::string key_;
};
}  // namespace

JsonDocument::JsonDocument(const std::string& text, std::size_t max_depth) {
  StrictBuilder b(root_, max_depth);
  try {
    json::sax_parse(text, &b);
  } catch (const std::invalid_argument&) {
    throw;
  } catch (const std::exception& e) {
    throw std::invalid_argument(e.what());
  }
  // The document no longer changes: node addresses are stable from here on.
  for (const auto& [ptr, t] : b.texts_) number_text_.emplace(&root_.at(json::json_pointer(ptr)), t);
}

Interval JsonDocument::enclosure(const json& number) const {
  if (number.is_number_integer()) {  // exact when the nearest double converts back to it
    const double v = number.get<double>();
    const bool exact = number.is_number_unsigned()
                           ? v < 0x1p64 && static_cast<std::uint64_t>(v) == number.get<std::uint64_t>()
                           : v >= -0x1p63 && v < 0x1p63 && static_cast<std::int64_t>(v) == number.get<std::int64_t>();
    if (exact) return Interval(v);
    return Interval(rounding::next_down(v), rounding::next_up(v));
  }
  const auto it = number_text_.find(&number);
  if (it != number_text_.end()) return decimal_enclosure(it->second);
  const double v = number.get<double>();  // a number not from the text: take it as it is
  return Interval(v);
}

Decimal JsonDocument::decimal(const json& number) const {
  std::string text;
  if (number.is_number_unsigned()) text = std::to_string(number.get<std::uint64_t>());
  else if (number.is_number_integer()) text = std::to_string(number.get<std::int64_t>());
  else if (const auto it = number_text_.find(&number); it != number_text_.end()) text = it->second;
  else {  // a number not from the text: the double's exact expansion
    char buf[1100];
    std::snprintf(buf, sizeof buf, "%.800e", number.get<double>());
    text = buf;
  }
  const auto d = Decimal::read(text);
  if (!d) throw std::invalid_argument("'" + text + "' is not a decimal number");
  return *d;
}

}  // namespace sdcp
