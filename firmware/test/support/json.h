// A minimal JSON reader for the shared test vectors (tests/vectors/*.json), test code only.
//
// Accepts standard JSON plus NaN, Infinity and -Infinity (Python's json writes them). Numbers
// keep their text, so integers up to 64 bits stay exact and reals go through strtod (the
// shortest round-trip text Python writes gives back the very same double).
#pragma once

#include <cctype>
#include <cerrno>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

namespace rk_json {

struct Value {
  enum class Type { kNull, kBool, kNumber, kString, kArray, kObject };
  Type type = Type::kNull;
  bool boolean = false;
  std::string text;  // number text or string contents
  std::vector<Value> items;
  std::vector<std::string> keys;  // object keys, parallel to items

  bool has(const std::string& key) const {
    for (const std::string& k : keys) {
      if (k == key) return true;
    }
    return false;
  }
  const Value& operator[](const std::string& key) const {
    for (size_t i = 0; i < keys.size(); ++i) {
      if (keys[i] == key) return items[i];
    }
    throw std::runtime_error("missing key " + key);
  }
  const Value& operator[](size_t index) const { return items.at(index); }
  size_t size() const { return items.size(); }
  double num() const {
    if (type != Type::kNumber) throw std::runtime_error("not a number");
    if (text == "NaN") return std::strtod("nan", nullptr);
    if (text == "Infinity") return std::strtod("inf", nullptr);
    if (text == "-Infinity") return -std::strtod("inf", nullptr);
    return std::strtod(text.c_str(), nullptr);
  }
  int64_t integer() const {
    if (type != Type::kNumber) throw std::runtime_error("not a number");
    errno = 0;
    const long long v = std::strtoll(text.c_str(), nullptr, 10);
    if (errno != 0) return static_cast<int64_t>(std::strtoull(text.c_str(), nullptr, 10));
    return v;
  }
  uint64_t uinteger() const { return std::strtoull(text.c_str(), nullptr, 10); }
  const std::string& str() const { return text; }
  bool truth() const { return boolean; }
};

class Parser {
 public:
  explicit Parser(const std::string& text) : s_(text) {}
  Value parse() {
    Value v = value();
    space();
    if (i_ != s_.size()) error("trailing characters");
    return v;
  }

 private:
  [[noreturn]] void error(const char* what) {
    throw std::runtime_error(std::string("JSON: ") + what + " at " + std::to_string(i_));
  }
  void space() {
    while (i_ < s_.size() && (s_[i_] == ' ' || s_[i_] == '\n' || s_[i_] == '\r' || s_[i_] == '\t')) ++i_;
  }
  bool literal(const char* word) {
    const size_t n = std::char_traits<char>::length(word);
    if (s_.compare(i_, n, word) == 0) {
      i_ += n;
      return true;
    }
    return false;
  }
  Value value() {
    space();
    if (i_ >= s_.size()) error("unexpected end");
    Value v;
    const char c = s_[i_];
    if (c == '{') {
      v.type = Value::Type::kObject;
      ++i_;
      space();
      if (s_[i_] == '}') {
        ++i_;
        return v;
      }
      while (true) {
        space();
        v.keys.push_back(string());
        space();
        if (s_[i_++] != ':') error("expected ':'");
        v.items.push_back(value());
        space();
        if (s_[i_] == ',') {
          ++i_;
        } else if (s_[i_] == '}') {
          ++i_;
          return v;
        } else {
          error("expected ',' or '}'");
        }
      }
    }
    if (c == '[') {
      v.type = Value::Type::kArray;
      ++i_;
      space();
      if (s_[i_] == ']') {
        ++i_;
        return v;
      }
      while (true) {
        v.items.push_back(value());
        space();
        if (s_[i_] == ',') {
          ++i_;
        } else if (s_[i_] == ']') {
          ++i_;
          return v;
        } else {
          error("expected ',' or ']'");
        }
      }
    }
    if (c == '"') {
      v.type = Value::Type::kString;
      v.text = string();
      return v;
    }
    if (literal("true")) {
      v.type = Value::Type::kBool;
      v.boolean = true;
      return v;
    }
    if (literal("false")) {
      v.type = Value::Type::kBool;
      return v;
    }
    if (literal("null")) return v;
    v.type = Value::Type::kNumber;
    if (literal("NaN")) {
      v.text = "NaN";
      return v;
    }
    if (literal("Infinity")) {
      v.text = "Infinity";
      return v;
    }
    if (literal("-Infinity")) {
      v.text = "-Infinity";
      return v;
    }
    const size_t start = i_;
    while (i_ < s_.size() && (std::isdigit(static_cast<unsigned char>(s_[i_])) || s_[i_] == '-' ||
                              s_[i_] == '+' || s_[i_] == '.' || s_[i_] == 'e' || s_[i_] == 'E')) {
      ++i_;
    }
    if (start == i_) error("unexpected character");
    v.text = s_.substr(start, i_ - start);
    return v;
  }
  std::string string() {
    if (s_[i_++] != '"') error("expected string");
    std::string out;
    while (i_ < s_.size() && s_[i_] != '"') {
      char c = s_[i_++];
      if (c == '\\') {
        const char e = s_[i_++];
        switch (e) {
          case 'n': out += '\n'; break;
          case 't': out += '\t'; break;
          case 'r': out += '\r'; break;
          case 'b': out += '\b'; break;
          case 'f': out += '\f'; break;
          case 'u': {
            const unsigned code = static_cast<unsigned>(std::stoul(s_.substr(i_, 4), nullptr, 16));
            i_ += 4;
            // UTF-8 encode (the vectors only hold BMP characters outside surrogates)
            if (code < 0x80) {
              out += static_cast<char>(code);
            } else if (code < 0x800) {
              out += static_cast<char>(0xC0 | (code >> 6));
              out += static_cast<char>(0x80 | (code & 0x3F));
            } else {
              out += static_cast<char>(0xE0 | (code >> 12));
              out += static_cast<char>(0x80 | ((code >> 6) & 0x3F));
              out += static_cast<char>(0x80 | (code & 0x3F));
            }
            break;
          }
          default: out += e;
        }
      } else {
        out += c;
      }
    }
    if (i_ >= s_.size()) error("unterminated string");
    ++i_;
    return out;
  }

  const std::string& s_;
  size_t i_ = 0;
};

#ifndef RK_VECTORS_DIR
#error "RK_VECTORS_DIR must name tests/vectors (the Makefile and platformio.ini set it)"
#endif

// Loads tests/vectors/<name>.
inline Value load_vectors(const std::string& name) {
  const std::string path = std::string(RK_VECTORS_DIR) + "/" + name;
  std::ifstream file(path);
  if (!file) throw std::runtime_error("cannot open " + path);
  std::stringstream text;
  text << file.rdbuf();
  const std::string contents = text.str();
  return Parser(contents).parse();
}

// "0a1bff" -> bytes
inline std::vector<uint8_t> hex(const std::string& text) {
  std::vector<uint8_t> out;
  for (size_t i = 0; i + 1 < text.size(); i += 2) {
    out.push_back(static_cast<uint8_t>(std::stoul(text.substr(i, 2), nullptr, 16)));
  }
  return out;
}

}  // namespace rk_json
