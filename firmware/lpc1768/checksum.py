"""Write the LPC17xx boot ROM's checksum into a raw image: vector 7 makes the sum of the
first eight vectors zero (UM10360 32.3.1.1), or the chip will not run the image."""
import struct
import sys

path = sys.argv[1]
with open(path, 'r+b') as image:
    vectors = list(struct.unpack('<8I', image.read(32)))
    vectors[7] = (-sum(vectors[:7])) & 0xFFFFFFFF
    image.seek(0)
    image.write(struct.pack('<8I', *vectors))
print(f'{path}: boot checksum 0x{vectors[7]:08x}')
