// Writing a file whole or not at all, for the C++ processes' output files that others read later
// (the payload file of ft_calibrate, perception_pcl's background snapshot); the same rule as
// Python's workcell.files.write_atomically.
//
// A process killed while writing (kill -9, a full disk, power loss) must not leave half a file
// that the next reader takes for a whole one; bench_reliability's kill of ft_calibrate at a random
// byte left one every time when the file was written in place. So the bytes go to a temporary
// file in the same folder (rename(2) needs one file system), are flushed to the disk (fsync), and
// then replace the target in one rename(2), which POSIX makes atomic: a reader sees the old file
// or the new one. The folder is fsynced so that the rename survives a crash. A failure on the way
// removes the temporary file and leaves the old target as it was.
#pragma once

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <stdexcept>
#include <string>

namespace workcell {

// Writes `bytes` to `path` atomically; std::runtime_error naming the path and the reason.
inline void write_file_atomically(const std::string& path, const std::string& bytes) {
  const std::string::size_type slash = path.rfind('/');
  const std::string folder = slash == std::string::npos ? "." : (slash == 0 ? "/" : path.substr(0, slash));
  const std::string name = slash == std::string::npos ? path : path.substr(slash + 1);
  // Hidden and ending in .tmp, as the Python writer's, so that no reader's pattern takes one a
  // killed writer left behind.
  std::string tmp = folder + "/." + name + ".XXXXXX.tmp";
  const int fd = ::mkstemps(tmp.data(), 4);
  auto fail = [&](const char* what) {
    const std::string reason = std::strerror(errno);
    throw std::runtime_error(path + ": " + what + ": " + reason);
  };
  if (fd < 0) fail("cannot create a temporary file beside it");
  std::size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const int saved = errno;
      ::close(fd);
      ::unlink(tmp.c_str());
      errno = saved;
      fail("write failed");
    }
    done += static_cast<std::size_t>(n);
  }
  if (::fsync(fd) != 0 || ::close(fd) != 0) {
    const int saved = errno;
    ::unlink(tmp.c_str());
    errno = saved;
    fail("cannot flush it to the disk");
  }
  // mkstemps makes the file 0600; a result file is as readable as one written with open(2).
  const mode_t mask = ::umask(0);
  ::umask(mask);
  ::chmod(tmp.c_str(), 0666 & ~mask);
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    const int saved = errno;
    ::unlink(tmp.c_str());
    errno = saved;
    fail("cannot replace it");
  }
  const int dir = ::open(folder.c_str(), O_RDONLY | O_DIRECTORY);
  if (dir >= 0) {  // the rename is done; only its durability depends on this
    ::fsync(dir);
    ::close(dir);
  }
}

}  // namespace workcell
