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
#include <utility>
#include <vector>

namespace endo {

// Writes bytes to path atomically (temp file + fsync + rename).
// Throws InputError(path, reason, ...) when the directory does not exist, is
// not writable, the disk is full, or path names a directory.
void write_file_atomic(const std::string& path, std::string_view bytes);

// Writes files that belong together (e.g. a report's JSON and HTML) so that a
// failure leaves all of them as they were, the new versions of none:
//   1. each is written to its "<path>.tmp.<pid>" and fsynced; any failure
//      removes every temporary and throws InputError naming that file's path;
//   2. each existing file is hard-linked (or else copied) to
//      "<path>.old.<pid>" (its previous version, kept until the end), then each temporary is renamed over its
//      path in order; a rename that fails puts the files already renamed back
//      (their previous versions, or removes those that did not exist), removes
//      the temporaries and throws InputError naming the path; a previous
//      version that cannot be put back either (then the new file stays at its
//      path) is kept as its "<path>.old.<pid>" and named in that error;
//   3. the previous versions are unlinked and the folders fsynced.
// A reader can see a mix of old and new files only during the renames of step
// 2 (microseconds), never a half-written file; a process killed there leaves
// the .old/.tmp files beside them.
void write_files_atomic(const std::vector<std::pair<std::string, std::string_view>>& files);

namespace file_util_testing {  // (not "testing": tests use nested testing namespaces)
// write_files_atomic's rename (std::rename while none is set, or after
// set_write_files_rename(nullptr)), so a test can fail a chosen rename. Not
// thread-safe: set it only while no write_files_atomic runs.
using RenameFunction = int (*)(const char* from, const char* to);
void set_write_files_rename(RenameFunction rename);
}  // namespace file_util_testing

// Reads the whole file in binary mode. Throws InputError naming the path when
// it does not exist, is a directory, or cannot be read.
std::string read_file(const std::string& path);

}  // namespace endo
