// Whole-file reading and crash-safe writing for every file the engine writes.
//
// write_file_atomic writes to "<path>.tmp.<pid>" in the same directory, flushes
// it to disk (fsync) and renames it over <path>, so a reader sees either the
// old file or the complete new one, never a half-written file. On any failure
// the temporary file is removed and an endo::InputError naming the path is
// thrown.
#pragma once

#include <string>
#include <string_view>

namespace endo {

// Writes bytes to path atomically (temp file + fsync + rename).
// Throws InputError(path, reason, ...) when the directory does not exist, is
// not writable, the disk is full, or path names a directory.
void write_file_atomic(const std::string& path, std::string_view bytes);

// Reads the whole file in binary mode. Throws InputError naming the path when
// it does not exist, is a directory, or cannot be read.
std::string read_file(const std::string& path);

}  // namespace endo
