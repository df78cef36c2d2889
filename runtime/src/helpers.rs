// koopcert runtime helpers: no_std, allocation-free.
//
// This file is compiled and tested as the `koopcert-runtime` crate and is
// copied VERBATIM into every generated controller crate (as `src/runtime.rs`),
// so it must only use `core` and must not depend on anything else.
//
// The elementary functions `exp`, `expm1`, `tanh`, `sin`, `cos`, `atan`,
// `log` and `scalbn` are ports of the FreeBSD msun / musl routines as found in
// rust-lang/libm (MIT licence), which carry this notice:
//
//   Copyright (C) 1993, 2004 by Sun Microsystems, Inc. All rights reserved.
//   Developed at SunPro, a Sun Microsystems, Inc. business.
//   Permission to use, copy, modify, and distribute this software is freely
//   granted, provided that this notice is preserved.
//
// Accuracy (measured against std in the runtime crate's tests): exp, expm1,
// sin, cos, atan, log within 1 ulp of std (glibc); tanh within 3 ulp; sqrt
// equals std (correctly rounded) on every tested input. The argument
// reduction of sin/cos is exact for |x| < 2^20·π/2 ≈ 1.6e6 and loses accuracy
// beyond (the large-argument Payne–Hanek path of msun is not included).

/// `|x|` (clears the sign bit).
#[inline]
pub fn abs(x: f64) -> f64 {
    f64::from_bits(x.to_bits() & 0x7fff_ffff_ffff_ffff)
}

/// `x · 2^n` without overflow in the intermediate (msun `scalbn`).
pub fn scalbn(x: f64, mut n: i32) -> f64 {
    let x1p1023 = f64::from_bits(0x7fe0_0000_0000_0000);
    let x1p53 = f64::from_bits(0x4340_0000_0000_0000);
    let x1p_1022 = f64::from_bits(0x0010_0000_0000_0000);
    let mut y = x;
    if n > 1023 {
        y *= x1p1023;
        n -= 1023;
        if n > 1023 {
            y *= x1p1023;
            n -= 1023;
            if n > 1023 {
                n = 1023;
            }
        }
    } else if n < -1022 {
        y *= x1p_1022 * x1p53;
        n += 1022 - 53;
        if n < -1022 {
            y *= x1p_1022 * x1p53;
            n += 1022 - 53;
            if n < -1022 {
                n = -1022;
            }
        }
    }
    y * f64::from_bits(((0x3ff + n) as u64) << 52)
}

/// Error-free product: `a·b = p + e` exactly (Dekker/Veltkamp, no FMA needed),
/// valid while `a·b` neither overflows nor underflows.
#[inline]
fn two_prod(a: f64, b: f64) -> (f64, f64) {
    const SPLIT: f64 = 134_217_729.0; // 2^27 + 1
    let p = a * b;
    let ca = SPLIT * a;
    let a_hi = ca - (ca - a);
    let a_lo = a - a_hi;
    let cb = SPLIT * b;
    let b_hi = cb - (cb - b);
    let b_lo = b - b_hi;
    let e = ((a_hi * b_hi - p) + a_hi * b_lo + a_lo * b_hi) + a_lo * b_lo;
    (p, e)
}

/// Square root, correctly rounded (Newton iteration, then the last bit fixed
/// with an exact residual). `sqrt(-0) = -0`, negative or NaN input gives NaN.
pub fn sqrt(x: f64) -> f64 {
    if x.is_nan() || x < 0.0 {
        return f64::NAN;
    }
    if x == 0.0 || x == f64::INFINITY {
        return x;
    }
    // Scale into [2^-2, 2^2) by an even power of two so every step stays normal.
    let e = ((x.to_bits() >> 52) & 0x7ff) as i32;
    let (m, half_shift) = if e == 0 {
        // subnormal: bring into the normal range first
        let m = x * f64::from_bits(0x4350_0000_0000_0000); // 2^54
        let e2 = ((m.to_bits() >> 52) & 0x7ff) as i32 - 1023;
        let k = e2 & !1;
        (scalbn(m, -k), k / 2 - 27)
    } else {
        let k = (e - 1023) & !1;
        (scalbn(x, -k), k / 2)
    };
    // m in [1, 4): initial guess from halving the exponent bits (< 7 % off), then Newton.
    let mut y = f64::from_bits((m.to_bits() >> 1) + 0x1ff8_0000_0000_0000);
    let mut i = 0;
    while i < 6 {
        y = 0.5 * (y + m / y);
        i += 1;
    }
    // Pick the neighbour with the smallest exact residual |c^2 - m|.
    let resid = |c: f64| -> f64 {
        let (p, e) = two_prod(c, c);
        abs((p - m) + e)
    };
    let down = f64::from_bits(y.to_bits() - 1);
    let up = f64::from_bits(y.to_bits() + 1);
    let mut best = y;
    let mut best_r = resid(y);
    let rd = resid(down);
    if rd < best_r {
        best = down;
        best_r = rd;
    }
    if resid(up) < best_r {
        best = up;
    }
    scalbn(best, half_shift)
}

/// `e^x` (msun `e_exp.c`, error < 1 ulp).
pub fn exp(mut x: f64) -> f64 {
    const HALF: [f64; 2] = [0.5, -0.5];
    const LN2HI: f64 = 6.93147180369123816490e-01;
    const LN2LO: f64 = 1.90821492927058770002e-10;
    const INVLN2: f64 = 1.44269504088896338700e+00;
    const P1: f64 = 1.66666666666666019037e-01;
    const P2: f64 = -2.77777777770155933842e-03;
    const P3: f64 = 6.61375632143793436117e-05;
    const P4: f64 = -1.65339022054652515390e-06;
    const P5: f64 = 4.13813679705723846039e-08;
    let x1p1023 = f64::from_bits(0x7fe0_0000_0000_0000);

    let hi: f64;
    let lo: f64;
    let k: i32;
    let mut hx = (x.to_bits() >> 32) as u32;
    let sign = (hx >> 31) as i32;
    hx &= 0x7fff_ffff;

    if hx >= 0x4086_232b {
        if x.is_nan() {
            return x;
        }
        if x > 709.782712893383973096 {
            return x * x1p1023;
        }
        if x < -745.13321910194110842 {
            return 0.0;
        }
    }
    if hx > 0x3fd6_2e42 {
        if hx >= 0x3ff0_a2b2 {
            k = (INVLN2 * x + HALF[sign as usize]) as i32;
        } else {
            k = 1 - sign - sign;
        }
        hi = x - k as f64 * LN2HI;
        lo = k as f64 * LN2LO;
        x = hi - lo;
    } else if hx > 0x3e30_0000 {
        k = 0;
        hi = x;
        lo = 0.0;
    } else {
        return 1.0 + x;
    }
    let xx = x * x;
    let c = x - xx * (P1 + xx * (P2 + xx * (P3 + xx * (P4 + xx * P5))));
    let y = 1.0 + (x * c / (2.0 - c) - lo + hi);
    if k == 0 {
        y
    } else {
        scalbn(y, k)
    }
}

/// `e^x − 1`, accurate near 0 (msun `s_expm1.c`, error < 1 ulp).
pub fn expm1(mut x: f64) -> f64 {
    const O_THRESHOLD: f64 = 7.09782712893383973096e+02;
    const LN2_HI: f64 = 6.93147180369123816490e-01;
    const LN2_LO: f64 = 1.90821492927058770002e-10;
    const INVLN2: f64 = 1.44269504088896338700e+00;
    const Q1: f64 = -3.33333333333331316428e-02;
    const Q2: f64 = 1.58730158725481460165e-03;
    const Q3: f64 = -7.93650757867487942473e-05;
    const Q4: f64 = 4.00821782732936239552e-06;
    const Q5: f64 = -2.01099218183624371326e-07;

    let hi: f64;
    let lo: f64;
    let k: i32;
    let c: f64;
    let mut t: f64;
    let mut y: f64;
    let mut ui = x.to_bits();
    let hx = ((ui >> 32) & 0x7fff_ffff) as u32;
    let sign = (ui >> 63) as i32;

    if hx >= 0x4043_687a {
        if x.is_nan() {
            return x;
        }
        if sign != 0 {
            return -1.0;
        }
        if x > O_THRESHOLD {
            return x * f64::from_bits(0x7fe0_0000_0000_0000);
        }
    }
    if hx > 0x3fd6_2e42 {
        if hx < 0x3ff0_a2b2 {
            if sign == 0 {
                hi = x - LN2_HI;
                lo = LN2_LO;
                k = 1;
            } else {
                hi = x + LN2_HI;
                lo = -LN2_LO;
                k = -1;
            }
        } else {
            k = (INVLN2 * x + if sign != 0 { -0.5 } else { 0.5 }) as i32;
            t = k as f64;
            hi = x - t * LN2_HI;
            lo = t * LN2_LO;
        }
        x = hi - lo;
        c = (hi - x) - lo;
    } else if hx < 0x3c90_0000 {
        return x;
    } else {
        c = 0.0;
        k = 0;
    }
    let hfx = 0.5 * x;
    let hxs = x * hfx;
    let r1 = 1.0 + hxs * (Q1 + hxs * (Q2 + hxs * (Q3 + hxs * (Q4 + hxs * Q5))));
    t = 3.0 - r1 * hfx;
    let mut e = hxs * ((r1 - t) / (6.0 - x * t));
    if k == 0 {
        return x - (x * e - hxs);
    }
    e = x * (e - c) - c;
    e -= hxs;
    if k == -1 {
        return 0.5 * (x - e) - 0.5;
    }
    if k == 1 {
        if x < -0.25 {
            return -2.0 * (e - (x + 0.5));
        }
        return 1.0 + 2.0 * (x - e);
    }
    ui = ((0x3ff + k) as u64) << 52;
    let twopk = f64::from_bits(ui);
    if !(0..=56).contains(&k) {
        y = x - e + 1.0;
        if k == 1024 {
            y = y * 2.0 * f64::from_bits(0x7fe0_0000_0000_0000);
        } else {
            y *= twopk;
        }
        return y - 1.0;
    }
    ui = ((0x3ff - k) as u64) << 52;
    let uf = f64::from_bits(ui);
    if k < 20 {
        y = (x - e + (1.0 - uf)) * twopk;
    } else {
        y = (x - (e + uf) + 1.0) * twopk;
    }
    y
}

/// `tanh(x)` (fdlibm `s_tanh.c` on top of [`expm1`], the branch structure
/// glibc uses; within 3 ulp of std, and equal to it in most cases).
pub fn tanh(x: f64) -> f64 {
    let bits = x.to_bits();
    let negative = bits >> 63 != 0;
    let ax = abs(x);
    let ix = ((bits >> 32) & 0x7fff_ffff) as u32;
    if ix >= 0x7ff0_0000 {
        // NaN stays NaN; tanh(±inf) = ±1
        if x.is_nan() {
            return x;
        }
        return if negative { -1.0 } else { 1.0 };
    }
    let z = if ix < 0x4036_0000 {
        // |x| < 22
        if ix < 0x3c80_0000 {
            // |x| < 2^-55
            return x * (1.0 + x);
        }
        if ix >= 0x3ff0_0000 {
            // |x| >= 1
            let t = expm1(2.0 * ax);
            1.0 - 2.0 / (t + 2.0)
        } else {
            let t = expm1(-2.0 * ax);
            -t / (t + 2.0)
        }
    } else {
        1.0
    };
    if negative {
        -z
    } else {
        z
    }
}

/// Argument reduction `x = n·π/2 + (y0 + y1)` (msun `__rem_pio2`, small and
/// medium arguments; exact for |x| < 2^20·π/2).
fn rem_pio2(x: f64) -> (i32, f64, f64) {
    const TO_INT: f64 = 1.5 / 2.2204460492503131e-16;
    const INV_PIO2: f64 = 6.36619772367581382433e-01;
    const PIO2_1: f64 = 1.57079632673412561417e+00;
    const PIO2_1T: f64 = 6.07710050650619224932e-11;
    const PIO2_2: f64 = 6.07710050630396597660e-11;
    const PIO2_2T: f64 = 2.02226624879595063154e-21;
    const PIO2_3: f64 = 2.02226624871116645580e-21;
    const PIO2_3T: f64 = 8.47842766036889956997e-32;

    let sign = (x.to_bits() >> 63) as i32;
    let ix = (x.to_bits() >> 32) as u32 & 0x7fff_ffff;

    let medium = |x: f64, ix: u32| -> (i32, f64, f64) {
        let f_n = (x * INV_PIO2 + TO_INT) - TO_INT;
        let n = f_n as i32;
        let mut r = x - f_n * PIO2_1;
        let mut w = f_n * PIO2_1T;
        let mut y0 = r - w;
        let ey = (y0.to_bits() >> 52) as i32 & 0x7ff;
        let ex = (ix >> 20) as i32;
        if ex - ey > 16 {
            let t = r;
            w = f_n * PIO2_2;
            r = t - w;
            w = f_n * PIO2_2T - ((t - r) - w);
            y0 = r - w;
            let ey = (y0.to_bits() >> 52) as i32 & 0x7ff;
            if ex - ey > 49 {
                let t = r;
                w = f_n * PIO2_3;
                r = t - w;
                w = f_n * PIO2_3T - ((t - r) - w);
                y0 = r - w;
            }
        }
        let y1 = (r - y0) - w;
        (n, y0, y1)
    };
    let fixed = |k: f64, n: i32| -> (i32, f64, f64) {
        if sign == 0 {
            let z = x - k * PIO2_1;
            let y0 = z - k * PIO2_1T;
            (n, y0, (z - y0) - k * PIO2_1T)
        } else {
            let z = x + k * PIO2_1;
            let y0 = z + k * PIO2_1T;
            (-n, y0, (z - y0) + k * PIO2_1T)
        }
    };

    if ix <= 0x400f_6a7a {
        if (ix & 0xfffff) == 0x921fb {
            return medium(x, ix);
        }
        if ix <= 0x4002_d97c {
            return fixed(1.0, 1);
        }
        return fixed(2.0, 2);
    }
    if ix <= 0x401c_463b {
        if ix <= 0x4015_fdbc {
            if ix == 0x4012_d97c {
                return medium(x, ix);
            }
            return fixed(3.0, 3);
        }
        if ix == 0x4019_21fb {
            return medium(x, ix);
        }
        return fixed(4.0, 4);
    }
    if ix >= 0x7ff0_0000 {
        let y0 = x - x;
        return (0, y0, y0);
    }
    medium(x, ix)
}

/// sin kernel on [−π/4, π/4] (msun `__kernel_sin`).
fn k_sin(x: f64, y: f64, iy: i32) -> f64 {
    const S1: f64 = -1.66666666666666324348e-01;
    const S2: f64 = 8.33333333332248946124e-03;
    const S3: f64 = -1.98412698298579493134e-04;
    const S4: f64 = 2.75573137070700676789e-06;
    const S5: f64 = -2.50507602534068634195e-08;
    const S6: f64 = 1.58969099521155010221e-10;
    let z = x * x;
    let w = z * z;
    let r = S2 + z * (S3 + z * S4) + z * w * (S5 + z * S6);
    let v = z * x;
    if iy == 0 {
        x + v * (S1 + z * r)
    } else {
        x - ((z * (0.5 * y - v * r) - y) - v * S1)
    }
}

/// cos kernel on [−π/4, π/4] (msun `__kernel_cos`).
fn k_cos(x: f64, y: f64) -> f64 {
    const C1: f64 = 4.16666666666666019037e-02;
    const C2: f64 = -1.38888888888741095749e-03;
    const C3: f64 = 2.48015872894767294178e-05;
    const C4: f64 = -2.75573143513906633035e-07;
    const C5: f64 = 2.08757232129817482790e-09;
    const C6: f64 = -1.13596475577881948265e-11;
    let z = x * x;
    let w = z * z;
    let r = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6));
    let hz = 0.5 * z;
    let w = 1.0 - hz;
    w + (((1.0 - w) - hz) + (z * r - x * y))
}

/// `sin(x)` (msun `s_sin.c`; see the accuracy note at the top of the file).
pub fn sin(x: f64) -> f64 {
    let ix = (x.to_bits() >> 32) as u32 & 0x7fff_ffff;
    if ix <= 0x3fe9_21fb {
        if ix < 0x3e50_0000 {
            return x;
        }
        return k_sin(x, 0.0, 0);
    }
    if ix >= 0x7ff0_0000 {
        return x - x;
    }
    let (n, y0, y1) = rem_pio2(x);
    match n & 3 {
        0 => k_sin(y0, y1, 1),
        1 => k_cos(y0, y1),
        2 => -k_sin(y0, y1, 1),
        _ => -k_cos(y0, y1),
    }
}

/// `cos(x)` (msun `s_cos.c`; see the accuracy note at the top of the file).
pub fn cos(x: f64) -> f64 {
    let ix = (x.to_bits() >> 32) as u32 & 0x7fff_ffff;
    if ix <= 0x3fe9_21fb {
        if ix < 0x3e46_a09e && x as i32 == 0 {
            return 1.0;
        }
        return k_cos(x, 0.0);
    }
    if ix >= 0x7ff0_0000 {
        return x - x;
    }
    let (n, y0, y1) = rem_pio2(x);
    match n & 3 {
        0 => k_cos(y0, y1),
        1 => -k_sin(y0, y1, 1),
        2 => -k_cos(y0, y1),
        _ => k_sin(y0, y1, 1),
    }
}

/// `atan(x)` (msun `s_atan.c`, error < 1 ulp). NaN stays NaN,
/// `atan(±inf) = ±π/2`, tiny `x` (including ±0) is returned as is.
pub fn atan(x: f64) -> f64 {
    const ATANHI: [f64; 4] = [
        4.63647609000806093515e-01, // atan(0.5)hi 0x3FDDAC67 0x0561BB4F
        7.85398163397448278999e-01, // atan(1.0)hi 0x3FE921FB 0x54442D18
        9.82793723247329054082e-01, // atan(1.5)hi 0x3FEF730B 0xD281F69B
        1.57079632679489655800e+00, // atan(inf)hi 0x3FF921FB 0x54442D18
    ];
    const ATANLO: [f64; 4] = [
        2.26987774529616870924e-17, // atan(0.5)lo 0x3C7A2B7F 0x222F65E2
        3.06161699786838301793e-17, // atan(1.0)lo 0x3C81A626 0x33145C07
        1.39033110312309984516e-17, // atan(1.5)lo 0x3C700788 0x7AF0CBBD
        6.12323399573676603587e-17, // atan(inf)lo 0x3C91A626 0x33145C07
    ];
    const AT: [f64; 11] = [
        3.33333333333329318027e-01,  // 0x3FD55555 0x5555550D
        -1.99999999998764832476e-01, // 0xBFC99999 0x9998EBC4
        1.42857142725034663711e-01,  // 0x3FC24924 0x920083FF
        -1.11111104054623557880e-01, // 0xBFBC71C6 0xFE231671
        9.09088713343650656196e-02,  // 0x3FB745CD 0xC54C206E
        -7.69187620504482999495e-02, // 0xBFB3B0F2 0xAF749A6D
        6.66107313738753120669e-02,  // 0x3FB10D66 0xA0D03D51
        -5.83357013379057348645e-02, // 0xBFADDE2D 0x52DEFD9A
        4.97687799461593236017e-02,  // 0x3FA97B4B 0x24760DEB
        -3.65315727442169155270e-02, // 0xBFA2B444 0x2C6A6C2F
        1.62858201153657823623e-02,  // 0x3F90AD3A 0xE322DA11
    ];

    let negative = x.to_bits() >> 63 != 0;
    let ix = (x.to_bits() >> 32) as u32 & 0x7fff_ffff;
    if ix >= 0x4410_0000 {
        // |x| >= 2^66: NaN stays NaN, otherwise ±π/2
        if x.is_nan() {
            return x;
        }
        let z = ATANHI[3] + ATANLO[3];
        return if negative { -z } else { z };
    }
    let mut t = x;
    let id: usize = if ix < 0x3fdc_0000 {
        // |x| < 0.4375
        if ix < 0x3e40_0000 {
            // |x| < 2^-27
            return x;
        }
        4 // no reduction
    } else {
        t = abs(x);
        if ix < 0x3ff3_0000 {
            // |x| < 1.1875
            if ix < 0x3fe6_0000 {
                // 7/16 <= |x| < 11/16
                t = (2.0 * t - 1.0) / (2.0 + t);
                0
            } else {
                // 11/16 <= |x| < 19/16
                t = (t - 1.0) / (t + 1.0);
                1
            }
        } else if ix < 0x4003_8000 {
            // |x| < 2.4375
            t = (t - 1.5) / (1.0 + 1.5 * t);
            2
        } else {
            // 2.4375 <= |x| < 2^66
            t = -1.0 / t;
            3
        }
    };
    // the sum of AT[i]·z^(i+1), i = 0..10, split into odd and even parts
    let z = t * t;
    let w = z * z;
    let s1 = z * (AT[0] + w * (AT[2] + w * (AT[4] + w * (AT[6] + w * (AT[8] + w * AT[10])))));
    let s2 = w * (AT[1] + w * (AT[3] + w * (AT[5] + w * (AT[7] + w * AT[9]))));
    if id == 4 {
        return t - t * (s1 + s2);
    }
    let z = ATANHI[id] - ((t * (s1 + s2) - ATANLO[id]) - t);
    if negative {
        -z
    } else {
        z
    }
}

/// Natural logarithm `ln(x)` (msun `e_log.c`, error < 1 ulp).
/// `log(±0) = −inf`, `log(x < 0) = NaN`, `log(+inf) = +inf`, NaN stays NaN;
/// subnormal `x` is scaled by 2^54 first.
pub fn log(x: f64) -> f64 {
    const LN2_HI: f64 = 6.93147180369123816490e-01; // 3fe62e42 fee00000
    const LN2_LO: f64 = 1.90821492927058770002e-10; // 3dea39ef 35793c76
    const LG1: f64 = 6.666666666666735130e-01; // 3FE55555 55555593
    const LG2: f64 = 3.999999999940941908e-01; // 3FD99999 9997FA04
    const LG3: f64 = 2.857142874366239149e-01; // 3FD24924 94229359
    const LG4: f64 = 2.222219843214978396e-01; // 3FCC71C5 1D8E78AF
    const LG5: f64 = 1.818357216161805012e-01; // 3FC74664 96CB03DE
    const LG6: f64 = 1.531383769920937332e-01; // 3FC39A09 D078C69F
    const LG7: f64 = 1.479819860511658591e-01; // 3FC2F112 DF3E5244

    let mut x = x;
    let mut hx = (x.to_bits() >> 32) as i32;
    let lx = x.to_bits() as u32;
    let mut k: i32 = 0;
    if hx < 0x0010_0000 {
        // x < 2^-1022, negative, or NaN with the sign bit set
        if ((hx & 0x7fff_ffff) as u32 | lx) == 0 {
            return f64::NEG_INFINITY; // log(±0)
        }
        if hx < 0 {
            return f64::NAN; // log(negative), log(-inf), log(-NaN)
        }
        // subnormal: scale up by 2^54
        k -= 54;
        x *= f64::from_bits(0x4350_0000_0000_0000);
        hx = (x.to_bits() >> 32) as i32;
    }
    if hx >= 0x7ff0_0000 {
        return x + x; // +inf or NaN
    }
    k += (hx >> 20) - 1023;
    hx &= 0x000f_ffff;
    // normalise x or x/2 into [sqrt(2)/2, sqrt(2))
    let i = (hx + 0x95f64) & 0x0010_0000;
    let high = (hx | (i ^ 0x3ff0_0000)) as u64;
    x = f64::from_bits((high << 32) | (x.to_bits() & 0xffff_ffff));
    k += i >> 20;
    let f = x - 1.0;
    if (0x000f_ffff & (2 + hx)) < 3 {
        // -2^-20 <= f < 2^-20
        if f == 0.0 {
            if k == 0 {
                return 0.0;
            }
            let dk = k as f64;
            return dk * LN2_HI + dk * LN2_LO;
        }
        let r = f * f * (0.5 - 0.33333333333333333 * f);
        if k == 0 {
            return f - r;
        }
        let dk = k as f64;
        return dk * LN2_HI - ((r - dk * LN2_LO) - f);
    }
    let s = f / (2.0 + f);
    let dk = k as f64;
    let z = s * s;
    let w = z * z;
    let t1 = w * (LG2 + w * (LG4 + w * LG6));
    let t2 = z * (LG1 + w * (LG3 + w * (LG5 + w * LG7)));
    let r = t2 + t1;
    if ((hx - 0x6147a) | (0x6b851 - hx)) > 0 {
        let hfsq = 0.5 * f * f;
        if k == 0 {
            f - (hfsq - s * (hfsq + r))
        } else {
            dk * LN2_HI - ((hfsq - (s * (hfsq + r) + dk * LN2_LO)) - f)
        }
    } else if k == 0 {
        f - s * (f - r)
    } else {
        dk * LN2_HI - ((s * (f - r) - dk * LN2_LO) - f)
    }
}

/// `x^k` for an integer `k` by binary powering (`x^0 = 1`, negative `k` as `1/x^|k|`).
pub fn powi(x: f64, k: i32) -> f64 {
    let mut e = k.unsigned_abs();
    let mut base = x;
    let mut acc = 1.0;
    while e > 0 {
        if e & 1 == 1 {
            acc *= base;
        }
        e >>= 1;
        if e > 0 {
            base *= base;
        }
    }
    if k < 0 {
        1.0 / acc
    } else {
        acc
    }
}

/// `Σ_i a_i b_i`, summed left to right.
#[inline]
pub fn dot<const N: usize>(a: &[f64; N], b: &[f64; N]) -> f64 {
    let mut s = 0.0;
    let mut i = 0;
    while i < N {
        s += a[i] * b[i];
        i += 1;
    }
    s
}

/// `M v` for a row-major `R × C` matrix.
pub fn mat_vec<const R: usize, const C: usize>(m: &[[f64; C]; R], v: &[f64; C]) -> [f64; R] {
    let mut out = [0.0; R];
    let mut i = 0;
    while i < R {
        out[i] = dot(&m[i], v);
        i += 1;
    }
    out
}

/// Clamp every component to `[-limit, limit]`.
pub fn saturate_box<const M: usize>(u: &[f64; M], limit: f64) -> [f64; M] {
    let mut out = *u;
    let mut i = 0;
    while i < M {
        if out[i] > limit {
            out[i] = limit;
        } else if out[i] < -limit {
            out[i] = -limit;
        }
        i += 1;
    }
    out
}

/// Scale `u` onto the ball `‖u‖₂ ≤ limit` if it lies outside (direction kept).
pub fn saturate_norm<const M: usize>(u: &[f64; M], limit: f64) -> [f64; M] {
    let norm = sqrt(dot(u, u));
    if norm <= limit {
        return *u;
    }
    let k = limit / norm;
    let mut out = [0.0; M];
    let mut i = 0;
    while i < M {
        out[i] = u[i] * k;
        i += 1;
    }
    out
}

/// Sontag's universal formula in its stable form, for `V̇ = a + b·u`
/// (`s = ‖b‖²`): `s = 0 → u = 0`; `a ≤ 0 → u = −b·s/(√(a²+s²) − a)`;
/// `a > 0 → u = −b·(a + √(a²+s²))/s`. The closed-loop derivative is then
/// `a + b·u = −√(a²+s²)`.
pub fn sontag<const M: usize>(a: f64, b: &[f64; M]) -> [f64; M] {
    let mut u = [0.0; M];
    sontag_into(a, b, &mut u);
    u
}

/// [`sontag`] for slices (`u.len() == b.len()`): [`sontag_scaled_into`] with
/// scale 1 (the same bits: `1·v = v`).
pub fn sontag_into(a: f64, b: &[f64], u: &mut [f64]) {
    sontag_scaled_into(a, b, 1.0, u);
}

/// Sontag's formula of the CLF `σW` (`scale` = σ > 0): the formula on
/// `(σa, σb)`. Every σ gives the same decrease set (`σa < 0` or `σb ≠ 0`
/// exactly where `a < 0` or `b ≠ 0`), so one certificate covers them all;
/// near the origin the gain grows with σ.
pub fn sontag_scaled<const M: usize>(a: f64, b: &[f64; M], scale: f64) -> [f64; M] {
    let mut u = [0.0; M];
    sontag_scaled_into(a, b, scale, &mut u);
    u
}

/// [`sontag_scaled`] for slices (`u.len() == b.len()`): the one
/// implementation, which the array forms and koopcert's in-tool evaluator
/// all call.
pub fn sontag_scaled_into(a: f64, b: &[f64], scale: f64, u: &mut [f64]) {
    let a = scale * a;
    let mut s = 0.0;
    let mut i = 0;
    while i < b.len() {
        let bi = scale * b[i];
        s += bi * bi;
        i += 1;
    }
    i = 0;
    if s == 0.0 {
        while i < u.len() {
            u[i] = 0.0;
            i += 1;
        }
        return;
    }
    let r = sqrt(a * a + s * s);
    let k = if a <= 0.0 { s / (r - a) } else { (a + r) / s };
    while i < u.len() {
        u[i] = -(scale * b[i]) * k;
        i += 1;
    }
}

/// Lin–Sontag's bounded universal formula for `‖u‖₂ < ū` (`u_bar`): with
/// `β = ū b` and `s = ‖β‖²`, `u = −ū β (a + √(a²+s²)) / (s (1 + √(1+s)))`,
/// written stably for `a ≤ 0` as `−ū β s / ((√(a²+s²) − a)(1 + √(1+s)))`.
/// Then `V̇ = a − (a + √(a²+s²))/(1 + √(1+s))`, negative wherever
/// `a < ū‖b‖₂`, and `‖u‖ < ū` there. Outside that set the formula can exceed
/// ū, so the result is finally projected onto the ball `‖u‖₂ ≤ ū`.
pub fn lin_sontag<const M: usize>(a: f64, b: &[f64; M], u_bar: f64) -> [f64; M] {
    let mut u = [0.0; M];
    lin_sontag_into(a, b, u_bar, &mut u);
    u
}

/// [`lin_sontag`] for slices (`u.len() == b.len()`):
/// [`lin_sontag_scaled_into`] with scale 1 (the same bits: `1·v = v`).
pub fn lin_sontag_into(a: f64, b: &[f64], u_bar: f64, u: &mut [f64]) {
    lin_sontag_scaled_into(a, b, u_bar, 1.0, u);
}

/// Lin–Sontag's formula of the CLF `σW` (`scale` = σ > 0): the formula on
/// `(σa, σb)`, still within `‖u‖₂ ≤ ū`. Every σ gives the same decrease set
/// (`σa < ū‖σb‖₂` exactly where `a < ū‖b‖₂`), so one certificate covers
/// them all; near the origin the gain grows with σ, which matters to the
/// loop under a zero-order hold.
pub fn lin_sontag_scaled<const M: usize>(
    a: f64,
    b: &[f64; M],
    u_bar: f64,
    scale: f64,
) -> [f64; M] {
    let mut u = [0.0; M];
    lin_sontag_scaled_into(a, b, u_bar, scale, &mut u);
    u
}

/// [`lin_sontag_scaled`] for slices (`u.len() == b.len()`): the one
/// implementation, which the array forms and koopcert's in-tool evaluator
/// all call.
pub fn lin_sontag_scaled_into(a: f64, b: &[f64], u_bar: f64, scale: f64, u: &mut [f64]) {
    let a = scale * a;
    // β = ū σ b, computed where it is used (no buffer: no allocation)
    let mut s = 0.0;
    let mut i = 0;
    while i < b.len() {
        let beta = u_bar * (scale * b[i]);
        s += beta * beta;
        i += 1;
    }
    i = 0;
    if s == 0.0 {
        while i < u.len() {
            u[i] = 0.0;
            i += 1;
        }
        return;
    }
    let r = sqrt(a * a + s * s);
    let d = 1.0 + sqrt(1.0 + s);
    let k = if a <= 0.0 { s / ((r - a) * d) } else { (a + r) / (s * d) };
    while i < u.len() {
        u[i] = -u_bar * (u_bar * (scale * b[i])) * k;
        i += 1;
    }
    saturate_norm_into(u, u_bar);
}

/// [`saturate_norm`] in place, for slices.
pub fn saturate_norm_into(u: &mut [f64], limit: f64) {
    let mut nn = 0.0;
    let mut i = 0;
    while i < u.len() {
        nn += u[i] * u[i];
        i += 1;
    }
    let norm = sqrt(nn);
    if norm <= limit {
        return;
    }
    let k = limit / norm;
    i = 0;
    while i < u.len() {
        u[i] *= k;
        i += 1;
    }
}
