// Internal helpers of the haptics file parsers: whitespace tokens and numbers
// with "file:line" errors (endo::InputError).
#pragma once

#include <charconv>
#include <cmath>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "engine/error.h"

namespace endo::haptics::detail {

inline std::vector<std::string_view> split_tokens(std::string_view line) {
  std::vector<std::string_view> out;
  std::size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && (line[i] == ' ' || line[i] == '\t' || line[i] == '\r' || line[i] == ',')) ++i;
    const std::size_t b = i;
    while (i < line.size() && !(line[i] == ' ' || line[i] == '\t' || line[i] == '\r' || line[i] == ',')) ++i;
    if (i > b) out.push_back(line.substr(b, i - b));
  }
  return out;
}

inline std::string where_line(const std::string& source, std::size_t line_no) {
  return source + ":" + std::to_string(line_no);
}

inline double parse_double(std::string_view tok, const std::string& where, const char* field) {
  double v = 0.0;
  const auto r = std::from_chars(tok.data(), tok.data() + tok.size(), v);
  if (r.ec != std::errc() || r.ptr != tok.data() + tok.size() || !std::isfinite(v)) {
    throw InputError(where + ": " + field, "'" + std::string(tok) + "'", "a finite number");
  }
  return v;
}

inline std::uint64_t parse_uint(std::string_view tok, const std::string& where, const char* field) {
  std::uint64_t v = 0;
  const auto r = std::from_chars(tok.data(), tok.data() + tok.size(), v);
  if (r.ec != std::errc() || r.ptr != tok.data() + tok.size()) {
    throw InputError(where + ": " + field, "'" + std::string(tok) + "'", "a non-negative integer");
  }
  return v;
}

// Calls fn(line_no, line) for every line, with '#' comments stripped.
template <class Fn>
void for_each_line(std::string_view text, Fn&& fn) {
  std::size_t line_no = 0, pos = 0;
  while (pos <= text.size()) {
    std::size_t end = text.find('\n', pos);
    if (end == std::string_view::npos) end = text.size();
    std::string_view line = text.substr(pos, end - pos);
    ++line_no;
    const std::size_t hash = line.find('#');
    if (hash != std::string_view::npos) line = line.substr(0, hash);
    fn(line_no, line);
    if (end == text.size()) break;
    pos = end + 1;
  }
}

}  // namespace endo::haptics::detail
