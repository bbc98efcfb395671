// JPEG encoding and decoding through libjpeg-turbo's libjpeg API (jpeglib.h).
#include "engine/render/jpeg.h"

// jpeglib.h needs size_t and FILE declared before it.
#include <cstddef>
#include <cstdio>
#include <csetjmp>
#include <cstdlib>
#include <cstring>

#include <jpeglib.h>

#include "engine/error.h"

namespace endo::render {

namespace {

// libjpeg reports errors through error_exit, which must not return: it
// formats the message and longjmps back to the setjmp in the caller (no C++
// object with a destructor lives between the two).
struct JpegErrorManager {
  jpeg_error_mgr mgr;
  std::jmp_buf jump;
  char message[JMSG_LENGTH_MAX];
};
[[noreturn]] void jpeg_error_longjmp(j_common_ptr c) {
  auto* e = reinterpret_cast<JpegErrorManager*>(c->err);
  (*c->err->format_message)(c, e->message);
  std::longjmp(e->jump, 1);
}
void jpeg_message_ignore(j_common_ptr) {}

// Returns false (and the message) on a libjpeg error. `out` and `size` come
// from jpeg_mem_dest (malloc'ed, the caller frees).
bool compress(const Frame& frame, const JpegParams& p, unsigned char** out, unsigned long* size, char* message) {
  jpeg_compress_struct c;
  JpegErrorManager err;
  c.err = jpeg_std_error(&err.mgr);
  err.mgr.error_exit = jpeg_error_longjmp;
  err.mgr.output_message = jpeg_message_ignore;
  if (setjmp(err.jump)) {
    std::memcpy(message, err.message, sizeof err.message);
    jpeg_destroy_compress(&c);
    return false;
  }
  jpeg_create_compress(&c);
  jpeg_mem_dest(&c, out, size);
  c.image_width = static_cast<JDIMENSION>(frame.width);
  c.image_height = static_cast<JDIMENSION>(frame.height);
  c.input_components = 4;
  c.in_color_space = JCS_EXT_RGBA;  // libjpeg-turbo: RGBA in, alpha ignored
  jpeg_set_defaults(&c);
  jpeg_set_quality(&c, p.quality, TRUE);
  if (!p.subsample)
    for (int i = 0; i < c.num_components; ++i) c.comp_info[i].h_samp_factor = c.comp_info[i].v_samp_factor = 1;
  c.dct_method = JDCT_ISLOW;
  jpeg_start_compress(&c, TRUE);
  const std::size_t stride = static_cast<std::size_t>(frame.width) * 4;
  while (c.next_scanline < c.image_height) {
    JSAMPROW row = const_cast<JSAMPROW>(frame.rgba.data() + c.next_scanline * stride);
    jpeg_write_scanlines(&c, &row, 1);
  }
  jpeg_finish_compress(&c);
  jpeg_destroy_compress(&c);
  return true;
}

bool decompress(const std::vector<std::uint8_t>& bytes, bool fancy, Frame& frame, char* message) {
  jpeg_decompress_struct d;
  JpegErrorManager err;
  d.err = jpeg_std_error(&err.mgr);
  err.mgr.error_exit = jpeg_error_longjmp;
  err.mgr.output_message = jpeg_message_ignore;
  if (setjmp(err.jump)) {
    std::memcpy(message, err.message, sizeof err.message);
    jpeg_destroy_decompress(&d);
    return false;
  }
  jpeg_create_decompress(&d);
  jpeg_mem_src(&d, bytes.data(), static_cast<unsigned long>(bytes.size()));
  jpeg_read_header(&d, TRUE);
  d.out_color_space = JCS_EXT_RGBA;
  d.do_fancy_upsampling = fancy ? TRUE : FALSE;
  d.dct_method = JDCT_ISLOW;
  jpeg_start_decompress(&d);
  frame.width = static_cast<int>(d.output_width);
  frame.height = static_cast<int>(d.output_height);
  frame.rgba.assign(static_cast<std::size_t>(d.output_width) * d.output_height * 4, 0);  // the caller's: no destructor skipped
  const std::size_t stride = static_cast<std::size_t>(d.output_width) * 4;
  while (d.output_scanline < d.output_height) {
    JSAMPROW row = frame.rgba.data() + d.output_scanline * stride;
    jpeg_read_scanlines(&d, &row, 1);
  }
  jpeg_finish_decompress(&d);
  jpeg_destroy_decompress(&d);
  return true;
}

}  // namespace

std::vector<std::uint8_t> encode_jpeg(const Frame& frame, const JpegParams& params) {
  if (frame.width <= 0 || frame.height <= 0 ||
      frame.rgba.size() != static_cast<std::size_t>(frame.width) * static_cast<std::size_t>(frame.height) * 4)
    throw InputError("encode_jpeg", "a frame of " + std::to_string(frame.width) + " x " + std::to_string(frame.height) +
                                        " with " + std::to_string(frame.rgba.size()) + " bytes",
                     "a non-empty RGBA frame (width x height x 4 bytes)");
  if (params.quality < 1 || params.quality > 100)
    throw InputError("encode_jpeg", "quality " + std::to_string(params.quality), "a quality from 1 to 100");
  unsigned char* out = nullptr;
  unsigned long size = 0;
  char message[JMSG_LENGTH_MAX] = {};
  const bool ok = compress(frame, params, &out, &size, message);
  std::vector<std::uint8_t> bytes;
  if (ok) bytes.assign(out, out + size);
  std::free(out);
  if (!ok) throw InputError("encode_jpeg", std::string("libjpeg: ") + message, "an encodable frame");
  return bytes;
}

Frame decode_jpeg(const std::vector<std::uint8_t>& bytes, const std::string& where, bool fancy_upsampling) {
  if (bytes.size() < 3 || bytes[0] != 0xFF || bytes[1] != 0xD8 || bytes[2] != 0xFF)
    throw InputError(where, "no JPEG start-of-image marker", "a JPEG file");
  Frame frame;
  char message[JMSG_LENGTH_MAX] = {};
  if (!decompress(bytes, fancy_upsampling, frame, message))
    throw InputError(where, std::string("a corrupt or truncated JPEG (libjpeg: ") + message + ")", "a readable JPEG");
  return frame;
}

}  // namespace endo::render
