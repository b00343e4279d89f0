"""Bounds every array count in an lcm-gen C++ header's decoder by the bytes the packet has left.

lcm-gen's C++ decoders size each variable-length array from its count field (`v.resize(this->n)`)
and then compute the array's byte size as an `int`; a hostile count (2^28 doubles) overflows that
product, passes the length check and reads far beyond the packet. Every element takes at least one
byte on the wire (an array of empty arrays aside, which no workcell message uses), so a count
that is negative or larger than the bytes left cannot belong to a valid packet: the decoder now returns -1 (refused) before it allocates. A string length below 1
(its NUL included) is refused the same way instead of throwing from std::string, and so is a
string whose first NUL is not its last byte (lcm's C++ encoder writes a string up to its first NUL). Run on each generated
header at build time (lcmtypes/CMakeLists.txt), so every type, present and future, is covered;
a resize of a form this script does not know stops the build rather than go unchecked.

lcm-gen's Python decoders loop `for i in range(self.n)` over arrays of arrays: a count of 2^31
with an inner size of 0 loops for minutes, and a negative one decodes as an empty array; and
`buf.read(self.n)` with a negative n reads the rest of the packet. Before each such loop or read
of a Python module's decoder the count is checked the same way (0 up to the packet's length),
raising ValueError, which every receiver already treats as a refused packet.

lcm-gen's Java decoders (lcm-spy's) allocate `new double[(int) n]` and `new char[ins.readInt()-1]`
straight from the packet: a count of 2^28 asks the JVM for gigabytes (OutOfMemoryError, an Error
lcm-spy does not catch) and a negative one throws NegativeArraySizeException. Each allocation is
now preceded by a check of its counts, and of their product, against the bytes the packet has
left (LCMDataInputStream.available()), throwing IOException, which lcm-spy reports as a decode
error of that message.

    python3 bound_array_counts.py HEADER.hpp|MODULE.py|CLASS.java...
"""
import re
import sys

MARK = "// count bounded by the bytes left (lcmtypes/bound_array_counts.py)"
RESIZE = re.compile(r"^(\s*)this->[\w\[\]]+\.resize\((this->\w+)\);\s*$")
CONSTANT_RESIZE = re.compile(r"^\s*this->[\w\[\]]+\.resize\(\d+\);\s*$")
# A string's length includes its NUL: below 1 it would be assigned a length of SIZE_MAX.
STRING_LENGTH = re.compile(r"^(\s*)if\((__\w+) > maxlen - pos\) return -1;\s*$")


def bound(text: str, name: str) -> str:
    out, inside, checked = [], False, 0
    for line in text.splitlines(keepends=True):
        if "::_decodeNoHash(" in line:
            inside = True
        elif inside and line.startswith("}"):
            inside = False
        string_length = STRING_LENGTH.match(line) if inside else None
        if string_length:
            indent, length = string_length.groups()
            # And its first NUL must be its terminator: lcm's encoder writes strlen() + 1 bytes, so a
            # string holding a NUL would re-encode shorter than getEncodedSize() says (found by
            # fuzz/ decode targets), and one without its NUL is not what any encoder writes.
            text_at = "static_cast<const char*>(buf) + offset + pos"
            line = (f"{indent}if({length} < 1 || {length} > maxlen - pos || "
                    f"memchr({text_at}, 0, {length}) != {text_at} + {length} - 1) return -1;  {MARK}\n")
        if inside and ".resize(" in line:
            match = RESIZE.match(line)
            if match:
                indent, count = match.groups()
                if not (out and MARK in out[-1]):
                    out.append(f"{indent}if ({count} < 0 || {count} > maxlen - pos) return -1;  {MARK}\n")
                    checked += 1
            elif not CONSTANT_RESIZE.match(line):
                sys.exit(f"bound_array_counts: {name}: an array resize of an unknown form: {line.strip()}")
        out.append(line)
    return "".join(out)


PY_LOOP = re.compile(r"^(\s*)for i\d+ in range\((self\.\w+)\):\s*$")
# A read sized by a count: a byte array (`self.mac = buf.read(self.mac_length)`) or a primitive one
# (`struct.unpack('>%dd' % self.n, buf.read(self.n * 8))`). BytesIO.read(-1) reads the rest of the
# packet, so a negative byte-array count decoded as "everything left" and was accepted whole (found
# by fuzz/python_targets.py py_decode: a dsa_command_t with mac_length -1); it is refused like a loop's.
PY_READ = re.compile(r"^(\s*)\S.*buf\.read\((self\.\w+)(?: \* \d+)?\)")


def bound_python(text: str) -> str:
    out, inside = [], False
    for line in text.splitlines(keepends=True):
        if line.strip().startswith("def "):
            inside = line.strip().startswith("def _decode_one(")
        match = (PY_LOOP.match(line) or PY_READ.match(line)) if inside else None
        if match and not (out and MARK.replace("//", "#") in out[-1]):
            indent, count = match.groups()
            out.append(f"{indent}if not 0 <= {count} <= len(buf.getbuffer()): raise ValueError("
                       f"'{count[5:]} = %d: not a count this packet can hold' % {count})  {MARK.replace('//', '#')}\n")
        out.append(line)
    return "".join(out)


JAVA_ARRAY = re.compile(r"^(\s*)this\.[\w\[\]]+ = new [\w.]+((?:\[\(int\) \w+\])+);\s*$")
JAVA_STRING = "__strbuf = new char[ins.readInt()-1];"
JAVA_LEFT = "(ins instanceof LCMDataInputStream ? ((LCMDataInputStream) ins).available() : Integer.MAX_VALUE)"


def bound_java(text: str, name: str) -> str:
    out, inside = [], False
    for line in text.splitlines(keepends=True):
        if "void _decodeRecursive(" in line:
            inside = True
        elif inside and line.startswith("    }"):
            inside = False
        if inside and JAVA_STRING in line:
            # A string's length includes its NUL: below 1 is as corrupt as beyond the packet.
            line = line.replace(JAVA_STRING, "{ final int __length = ins.readInt() - 1; if (__length < 0 || "
                                f"__length >= {JAVA_LEFT}) throw new IOException(\"string length \" + (__length + 1) + "
                                "\": not a length this packet can hold\"); __strbuf = new char[__length]; }  "
                                "/* " + MARK[3:] + " */")
        match = JAVA_ARRAY.match(line) if inside else None
        if match and not (out and MARK in out[-1]):
            indent, dims = match.groups()
            counts = [c for c in re.findall(r"\(int\) (\w+)", dims) if not c.isdigit()]
            if counts:
                product = " * ".join(f"(long) this.{c}" for c in counts)
                negative = " || ".join(f"this.{c} < 0" for c in counts)
                values = ' + " x " + '.join(f"this.{c}" for c in counts)
                out.append(f'{indent}if ({negative} || {product} > {JAVA_LEFT}) throw new IOException("'
                           f'{" x ".join(counts)} = " + {values} + ": not a count this packet can hold");  {MARK}\n')
        elif inside and " = new " in line and "[" in line and MARK not in line and "new String(" not in line:
            sys.exit(f"bound_array_counts: {name}: an array allocation of an unknown form: {line.strip()}")
        out.append(line)
    return "".join(out)


def main(paths):
    for path in paths:
        with open(path, encoding="utf-8") as f:
            text = f.read()
        if path.endswith(".py"):
            bounded = bound_python(text)
        elif path.endswith(".java"):
            bounded = bound_java(text, path)
        else:
            bounded = bound(text, path)
        if bounded != text:
            with open(path, "w", encoding="utf-8") as f:
                f.write(bounded)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
