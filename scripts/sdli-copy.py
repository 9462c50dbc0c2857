#!/usr/bin/env python3
# usage: python3 scripts/sdli-copy.py IN.safetensors OUT.safetensors
# Writes a copy of an `lsdppo export` safetensors file whose sdp_config carries the
# default SDLI gate (T_min 1, T_max 3, psi 0.2, kappa 0.9): the same weights, for a sweep
# over psi of a model that was trained without SDLI (the gate only changes T per state).
import json, struct, sys
src, dst = sys.argv[1], sys.argv[2]
b = open(src, 'rb').read()
n = struct.unpack('<Q', b[:8])[0]
head = json.loads(b[8:8 + n])
cfg = json.loads(head['__metadata__']['sdp_config'])
cfg['sdli'] = {"t_min": 1.0, "t_max": 3.0, "psi_max": 0.2, "kappa": 0.9, "eta": 1e-6,
               "inverted": False, "warmup_iters": 10}
head['__metadata__']['sdp_config'] = json.dumps(cfg)
h = json.dumps(head, separators=(',', ':')).encode()
h += b' ' * ((8 - len(h) % 8) % 8)
open(dst, 'wb').write(struct.pack('<Q', len(h)) + h + b[8 + n:])
