#include "engine/file_util.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <system_error>

#include "engine/error.h"

namespace endo {

namespace {

std::string errno_text(int err) { return std::generic_category().message(err); }

// Closes fd (if open) and removes the temporary file; never throws.
void discard_temp(int fd, const std::string& temp) {
  if (fd >= 0) ::close(fd);
  ::unlink(temp.c_str());
}

}  // namespace

namespace {

// Step 1 of both writers: the bytes into "<path>.tmp.<pid>", fsynced and
// closed. Returns the temporary's name; on failure removes it and throws.
std::string write_temp(const std::string& path, std::string_view bytes) {
  if (path.empty()) throw InputError("(empty path)", "an empty output path", "a file path");
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) {
    throw InputError(path, "the output path is a directory", "a file path");
  }
  const std::string temp = path + ".tmp." + std::to_string(static_cast<long>(::getpid()));
  int fd = ::open(temp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) {
    const int err = errno;
    throw InputError(path, "cannot create temporary file '" + temp + "': " + errno_text(err),
                     "an existing, writable directory");
  }
  const char* data = bytes.data();
  std::size_t left = bytes.size();
  while (left > 0) {
    const ssize_t n = ::write(fd, data, left);
    if (n < 0) {
      if (errno == EINTR) continue;
      const int err = errno;
      discard_temp(fd, temp);
      throw InputError(path, "write failed: " + errno_text(err), "space on the device and a writable file");
    }
    data += n;
    left -= static_cast<std::size_t>(n);
  }
  if (::fsync(fd) != 0) {
    const int err = errno;
    discard_temp(fd, temp);
    throw InputError(path, "fsync failed: " + errno_text(err), "a device that accepts writes");
  }
  if (::close(fd) != 0) {
    const int err = errno;
    discard_temp(-1, temp);
    throw InputError(path, "close failed: " + errno_text(err), "a device that accepts writes");
  }
  return temp;
}

// Make a rename durable: fsync the file's directory (best effort; some file
// systems refuse fsync on directories, which does not lose the data).
void sync_parent(const std::string& path) {
  std::filesystem::path dir = std::filesystem::path(path).parent_path();
  if (dir.empty()) dir = ".";
  const int dfd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dfd >= 0) {
    (void)::fsync(dfd);
    ::close(dfd);
  }
}

}  // namespace

void write_file_atomic(const std::string& path, std::string_view bytes) {
  const std::string temp = write_temp(path, bytes);
  if (std::rename(temp.c_str(), path.c_str()) != 0) {
    const int err = errno;
    discard_temp(-1, temp);
    throw InputError(path, "cannot rename '" + temp + "' over it: " + errno_text(err),
                     "a path that can be replaced");
  }
  sync_parent(path);
}

namespace {
file_util_testing::RenameFunction g_rename = nullptr;
int do_rename(const char* from, const char* to) { return g_rename ? g_rename(from, to) : std::rename(from, to); }
}  // namespace

void file_util_testing::set_write_files_rename(RenameFunction rename) { g_rename = rename; }

void write_files_atomic(const std::vector<std::pair<std::string, std::string_view>>& files) {
  // 1. Every temporary, complete on disk.
  std::vector<std::string> temps;
  temps.reserve(files.size());
  try {
    for (const auto& [path, bytes] : files) temps.push_back(write_temp(path, bytes));
  } catch (...) {
    for (const std::string& t : temps) discard_temp(-1, t);
    throw;
  }
  // 2. Keep the previous versions, then rename in order; undo on failure.
  const std::string pid = std::to_string(static_cast<long>(::getpid()));
  std::vector<std::string> previous(files.size());  // "" when there was none
  auto drop_previous = [&] {
    for (const std::string& old : previous)
      if (!old.empty()) ::unlink(old.c_str());
  };
  for (std::size_t i = 0; i < files.size(); ++i) {
    const std::string& path = files[i].first;
    std::error_code ec;
    if (!std::filesystem::exists(path, ec)) continue;
    const std::string old = path + ".old." + pid;
    ::unlink(old.c_str());
    const bool linked = ::link(path.c_str(), old.c_str()) == 0;
    const int link_err = errno;
    if (!linked && !std::filesystem::copy_file(path, old, std::filesystem::copy_options::overwrite_existing, ec)) {
      for (const std::string& t : temps) discard_temp(-1, t);
      drop_previous();
      throw InputError(path,
                       "cannot keep its previous version as '" + old + "': " + errno_text(link_err) +
                           (ec ? "; copy: " + ec.message() : std::string()),
                       "a folder where files can be linked or copied");
    }
    previous[i] = old;
  }
  for (std::size_t i = 0; i < files.size(); ++i) {
    if (do_rename(temps[i].c_str(), files[i].first.c_str()) == 0) continue;
    const int err = errno;
    // Back to what was there. A previous version that cannot be put back is
    // then the only copy of that file's old contents: it is kept (not
    // unlinked with the others) and named in the error.
    std::string kept;
    for (std::size_t j = 0; j < i; ++j) {
      if (!previous[j].empty()) {
        if (do_rename(previous[j].c_str(), files[j].first.c_str()) != 0) {
          const int restore_err = errno;
          kept += (kept.empty() ? "" : "; ") + std::string("'") + previous[j] + "' (the previous '" + files[j].first +
                  "', not restored: " + errno_text(restore_err) + ")";
        }
        previous[j].clear();  // renamed back, or kept
      } else {
        ::unlink(files[j].first.c_str());
      }
    }
    for (std::size_t j = i; j < files.size(); ++j) discard_temp(-1, temps[j]);
    drop_previous();  // those of the files not yet replaced: links to what is still there
    throw InputError(files[i].first,
                     "cannot rename '" + temps[i] + "' over it: " + errno_text(err) +
                         (kept.empty() ? std::string() : "; kept " + kept),
                     "a path that can be replaced");
  }
  // 3. Done: the previous versions go.
  drop_previous();
  for (const auto& f : files) sync_parent(f.first);
}

std::string read_file(const std::string& path) {
  std::error_code ec;
  const auto status = std::filesystem::status(path, ec);
  if (ec || !std::filesystem::exists(status)) {
    throw InputError(path, "file not found", "an existing, readable file");
  }
  if (std::filesystem::is_directory(status)) {
    throw InputError(path, "is a directory", "a regular file");
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    const int err = errno;
    throw InputError(path, "cannot open: " + errno_text(err), "a readable file");
  }
  std::string bytes;
  in.seekg(0, std::ios::end);
  const std::streamoff size = in.tellg();
  in.seekg(0, std::ios::beg);
  if (size > 0) {
    bytes.resize(static_cast<std::size_t>(size));
    in.read(bytes.data(), size);
    if (in.gcount() != size) {
      throw InputError(path, "read " + std::to_string(in.gcount()) + " of " + std::to_string(size) + " bytes",
                       "the whole file to be readable");
    }
  } else {
    // Size unknown (pipe, /proc): read until end of file.
    in.clear();
    bytes.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  }
  if (in.bad()) throw InputError(path, "read error", "a readable file");
  return bytes;
}

}  // namespace endo
