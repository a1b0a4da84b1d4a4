// JSON text written straight into a string, for results too large to build as a document first.
//
// What:   JsonWriter appends objects, arrays, keys and values as they come (no tree, no per-node
//         allocation). The text is the one nlohmann::json::dump() gives for the same values: no
//         spaces; a double in its shortest round-trip digits, fixed for decimal exponents -4..14
//         (an integral value keeps ".0"), else d.ddde+XX; a non-finite double is null; strings
//         escaped as nlohmann does (\b \f \n \r \t, other control bytes \u00XX, the rest as is).
//         Keys are written in the order given: a caller that wants dump()'s sorted keys gives them
//         sorted.
#pragma once

#include <string>
#include <string_view>
#include <vector>

namespace sdcp {

class JsonWriter {
 public:
  JsonWriter& begin_object() { return open('{'); }
  JsonWriter& end_object() { return close('}'); }
  JsonWriter& begin_array() { return open('['); }
  JsonWriter& end_array() { return close(']'); }
  JsonWriter& key(std::string_view k);  // the next value is this key's
  JsonWriter& number(double x);
  JsonWriter& integer(long long x);
  JsonWriter& boolean(bool x);
  JsonWriter& string(std::string_view s);
  JsonWriter& null();

  // The text so far (complete once every container is closed).
  const std::string& text() const { return out_; }
  std::string take() { return std::move(out_); }

 private:
  JsonWriter& open(char c);
  JsonWriter& close(char c);
  void element();  // a comma before every element of a container but its first
  void quoted(std::string_view s);

  std::string out_;
  std::vector<bool> empty_;  // per open container: nothing written in it yet
  bool after_key_ = false;
};

// A double as nlohmann::json::dump() writes it (see above).
void append_json_number(std::string& out, double x);

}  // namespace sdcp
