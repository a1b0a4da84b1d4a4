// JSON text straight into a string (see json_writer.hpp).
#include "sdcp/json_writer.hpp"

#include <charconv>
#include <cmath>

namespace sdcp {

void append_json_number(std::string& out, double x) {
  if (!std::isfinite(x)) {
    out += "null";
    return;
  }
  if (x == 0.0) {
    out += std::signbit(x) ? "-0.0" : "0.0";
    return;
  }
  // The shortest digits that read back as x, from the scientific form d[.ddd]e[+-]XX.
  char sci[32];
  const char* end = std::to_chars(sci, sci + sizeof sci, x, std::chars_format::scientific).ptr;
  const char* p = sci;
  if (*p == '-') {
    out += '-';
    ++p;
  }
  char digits[24];
  int len = 0;
  for (; *p != 'e'; ++p)
    if (*p != '.') digits[len++] = *p;
  const char* q = p + 1;  // the exponent: a sign, then digits
  const bool negative = *q == '-';
  if (*q == '-' || *q == '+') ++q;
  int exponent = 0;
  std::from_chars(q, end, exponent);
  if (negative) exponent = -exponent;
  const int n = exponent + 1;  // the decimal point comes after n digits
  const std::string_view d(digits, static_cast<std::size_t>(len));
  if (len <= n && n <= 15) {  // an integral value: the digits, zeros, ".0"
    out += d;
    out.append(static_cast<std::size_t>(n - len), '0');
    out += ".0";
  } else if (0 < n && n <= 15) {
    out += d.substr(0, static_cast<std::size_t>(n));
    out += '.';
    out += d.substr(static_cast<std::size_t>(n));
  } else if (-4 < n && n <= 0) {
    out += "0.";
    out.append(static_cast<std::size_t>(-n), '0');
    out += d;
  } else {  // d.ddde+XX, the exponent with at least two digits
    out += d[0];
    if (len > 1) {
      out += '.';
      out += d.substr(1);
    }
    const int e = n - 1;
    out += e < 0 ? "e-" : "e+";
    const int a = std::abs(e);
    if (a < 10) out += '0';
    out += std::to_string(a);
  }
}

JsonWriter& JsonWriter::key(std::string_view k) {
  element();
  quoted(k);
  out_ += ':';
  after_key_ = true;
  return *this;
}

JsonWriter& JsonWriter::number(double x) {
  element();
  append_json_number(out_, x);
  return *this;
}

JsonWriter& JsonWriter::integer(long long x) {
  element();
  out_ += std::to_string(x);
  return *this;
}

JsonWriter& JsonWriter::boolean(bool x) {
  element();
  out_ += x ? "true" : "false";
  return *this;
}

JsonWriter& JsonWriter::string(std::string_view s) {
  element();
  quoted(s);
  return *this;
}

JsonWriter& JsonWriter::null() {
  element();
  out_ += "null";
  return *this;
}

JsonWriter& JsonWriter::open(char c) {
  element();
  out_ += c;
  empty_.push_back(true);
  return *this;
}

JsonWriter& JsonWriter::close(char c) {
  out_ += c;
  empty_.pop_back();
  return *this;
}

void JsonWriter::element() {
  if (after_key_) {  // a key's value: the key wrote the separator
    after_key_ = false;
    return;
  }
  if (empty_.empty()) return;
  if (!empty_.back()) out_ += ',';
  empty_.back() = false;
}

void JsonWriter::quoted(std::string_view s) {
  static const char hex[] = "0123456789abcdef";
  out_ += '"';
  for (const char ch : s) {
    const auto c = static_cast<unsigned char>(ch);
    switch (c) {
      case '"': out_ += "\\\""; break;
      case '\\': out_ += "\\\\"; break;
      case '\b': out_ += "\\b"; break;
      case '\f': out_ += "\\f"; break;
      case '\n': out_ += "\\n"; break;
      case '\r': out_ += "\\r"; break;
      case '\t': out_ += "\\t"; break;
      default:
        if (c < 0x20) {
          out_ += "\\u00";
          out_ += hex[c >> 4];
          out_ += hex[c & 15];
        } else {
          out_ += ch;
        }
    }
  }
  out_ += '"';
}

}  // namespace sdcp
