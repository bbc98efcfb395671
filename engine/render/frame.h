// Rendered frames and their sinks (issue 5 item 5): RGBA8 images, PNG
// encoding to memory (for streaming) and numbered PNG files written
// atomically, and the built-in 5×7 bitmap font of the HUD.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace endo::render {

// RGBA, 8 bits per channel, row 0 at the top, rows packed (width × 4 bytes).
struct Frame {
  int width = 0;
  int height = 0;
  std::vector<std::uint8_t> rgba;
};

// PNG (8-bit RGBA, no interlace, zlib level 1, Sub filter: fast for streaming) in memory.
std::vector<std::uint8_t> encode_png(const Frame& frame);
// Decodes any 8-bit PNG that libpng reads (grey, RGB, RGBA, palette) into
// RGBA. Throws endo::InputError(where, ...) for bytes that are not a PNG.
Frame decode_png(const std::vector<std::uint8_t>& bytes, const std::string& where = "png");
Frame read_png(const std::string& path);  // InputError naming the path

// Numbered PNG files dir/<prefix>000001.png, 000002.png, … each written with
// endo::write_file_atomic (a reader never sees half a frame).
class PngSequenceSink {
 public:
  explicit PngSequenceSink(std::string directory, std::string prefix = "frame_", int first_number = 1);
  // Writes the frame as the next file and returns its path. InputError when
  // the directory is missing or not writable.
  std::string write(const Frame& frame);
  int next_number() const { return next_; }

 private:
  std::string directory_;
  std::string prefix_;
  int next_;
};

// The HUD font: 5×7 glyphs (digits, A–Z, a–z drawn as capitals, space and
// . , : - + / % ( ) = _ < > ' #). Unknown characters draw as a hollow box.
// Draws `text` with its top-left corner at (x, y), each font pixel a
// scale × scale block in `rgb`, with a one-pixel darker shadow so it reads on
// any background. Clipped to the frame.
void draw_text(Frame& frame, int x, int y, const std::string& text, int scale, std::uint8_t r, std::uint8_t g,
               std::uint8_t b);
// Width in pixels of text drawn at scale (6 font columns per character, the
// last one blank).
int text_width(const std::string& text, int scale);
// The glyph rows of c (bit 4 = leftmost column), or nullptr when the font has
// no glyph for it.
const std::uint8_t* glyph_rows(char c);

}  // namespace endo::render
