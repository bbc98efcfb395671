// The `endotrainer` command.
#include <cstdio>
#include <cstring>

int main(int argc, char** argv) {
  if (argc < 2 || std::strcmp(argv[1], "--help") == 0) {
    std::puts("usage: endotrainer COMMAND [ARGS]\n\ncommands:\n  (none yet)");
    return argc < 2 ? 2 : 0;
  }
  std::fprintf(stderr, "endotrainer: unknown command '%s'\n", argv[1]);
  return 2;
}
