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

void write_file_atomic(const std::string& path, std::string_view bytes) {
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
  if (std::rename(temp.c_str(), path.c_str()) != 0) {
    const int err = errno;
    discard_temp(-1, temp);
    throw InputError(path, "cannot rename '" + temp + "' over it: " + errno_text(err),
                     "a path that can be replaced");
  }
  // Make the rename itself durable: fsync the directory (best effort; some
  // file systems refuse fsync on directories, which does not lose the data).
  std::filesystem::path dir = std::filesystem::path(path).parent_path();
  if (dir.empty()) dir = ".";
  const int dfd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dfd >= 0) {
    (void)::fsync(dfd);
    ::close(dfd);
  }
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
