"""Rewrites the loop-control operand of each OpLoopMerge in a SPIR-V module, in order.
usage: loopctl.py IN.spv OUT.spv CONTROLS   (CONTROLS: one letter per loop, n=None u=Unroll d=DontUnroll, or - to list)"""
import struct, sys
data = open(sys.argv[1], 'rb').read()
w = list(struct.unpack('<%dI' % (len(data) // 4), data))
ctl = sys.argv[3]
code = {'n': 0, 'u': 1, 'd': 2}
i, k, fn = 5, 0, None
while i < len(w):
    op, n = w[i] & 0xffff, w[i] >> 16
    if op == 54:
        fn = w[i + 2]
    if op == 246:
        if ctl == '-':
            print(k, 'function', fn, 'control', w[i + 3])
        else:
            w[i + 3] = code[ctl[k]]
        k += 1
    i += n
if ctl != '-':
    assert k == len(ctl), (k, ctl)
    open(sys.argv[2], 'wb').write(struct.pack('<%dI' % len(w), *w))
