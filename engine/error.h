// Errors for bad input at the edges of the engine (files, parameters, scenarios).
//
// A bad file or parameter is reported with where it is (file, field or line),
// what was found and what was expected. Bake-time code throws InputError; the
// 1 ms step never throws (it counts faults in State instead).
#pragma once

#include <stdexcept>
#include <string>

namespace endo {

class InputError : public std::runtime_error {
 public:
  // where: "renal.nrrd", "renal.nrrd: field 'sizes'", "scenario.yaml:12:3: limits.max_force_N"
  InputError(std::string where, std::string found, std::string expected)
      : std::runtime_error(where + ": " + found + "; expected " + expected),
        where_(std::move(where)),
        found_(std::move(found)),
        expected_(std::move(expected)) {}

  const std::string& where() const noexcept { return where_; }
  const std::string& found() const noexcept { return found_; }
  const std::string& expected() const noexcept { return expected_; }

 private:
  std::string where_;
  std::string found_;
  std::string expected_;
};

}  // namespace endo
