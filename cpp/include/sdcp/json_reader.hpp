// Strict JSON reading for the files users give the engine.
//
// What:   JsonDocument(text) parses like nlohmann::json::parse, but refuses a repeated key in an
//         object (a typo must not silently change the meaning: the last one would win) and nesting
//         deeper than max_depth, and keeps the decimal text of every non-integer number so a value
//         can be enclosed as the real number written, not its nearest double (enclosure()).
// Errors: std::invalid_argument with the position and what is wrong.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <unordered_map>

#include "sdcp/interval.hpp"

namespace sdcp {

class JsonDocument {
 public:
  explicit JsonDocument(const std::string& text, std::size_t max_depth = 256);
  JsonDocument(const JsonDocument&) = delete;  // number texts are keyed by node address
  JsonDocument& operator=(const JsonDocument&) = delete;

  const nlohmann::json& root() const { return root_; }
  // The real number a JSON number node denotes, enclosed (exact when it is a double; integers
  // beyond 2^53 and inexact decimals get their two neighbouring doubles).
  Interval enclosure(const nlohmann::json& number) const;
  // The real number a JSON number node denotes, exactly (to compare written numbers as reals).
  Decimal decimal(const nlohmann::json& number) const;

 private:
  nlohmann::json root_;
  std::unordered_map<const nlohmann::json*, std::string> number_text_;
};

}  // namespace sdcp
