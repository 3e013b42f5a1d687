//! Pins the CPU kernels that libtorch and OpenBLAS pick at run time, so that a seed gives
//! the same run, to the bit, on every x86-64 machine with AVX2 and FMA.
//!
//! OpenBLAS (Debian's libopenblas0-pthread is built with DYNAMIC_ARCH) chooses its kernel
//! table (SkylakeX, Haswell, Zen, Sandybridge, ...) from CPUID in a library constructor,
//! before `main`; its GEMM kernels sum in different orders and with or without FMA, so
//! every linear layer's addmm (`sgemm_`) rounds by CPU. Its exported
//! `gotoblas_dynamic_quit` / `gotoblas_dynamic_init` drop that choice and make it again,
//! reading `OPENBLAS_CORETYPE`; both run here before any BLAS call. ATen reads
//! `ATEN_CPU_CAPABILITY` once, at the first dispatched op, so setting it here suffices.
//! Haswell and avx2 are the kernels every AVX2 + FMA machine can run (1.13's default
//! capability there is avx2 already, avx512 being opt-in; the pin also overrides a user's
//! ATEN_CPU_CAPABILITY). One BLAS thread, as the scripts' OPENBLAS_NUM_THREADS=1 gives.

use std::ffi::{c_char, c_int, c_void, CStr};

extern "C" {
    fn dlsym(handle: *mut c_void, symbol: *const c_char) -> *mut c_void;
}

/// A symbol of any loaded library (glibc's RTLD_DEFAULT is the null handle).
fn symbol(name: &CStr) -> *mut c_void {
    // SAFETY: dlsym takes a NUL-terminated name and only looks it up.
    unsafe { dlsym(std::ptr::null_mut(), name.as_ptr()) }
}

/// OpenBLAS's kernel table and ATen's CPU capability, pinned; the error says what was not.
pub fn pin() -> Result<(), String> {
    #[cfg(target_arch = "x86_64")]
    if !(std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma"))
    {
        return Err("no AVX2 and FMA: CPU kernels left to libtorch and OpenBLAS".into());
    }
    #[cfg(not(target_arch = "x86_64"))]
    return Err("not x86-64: CPU kernels left to libtorch and OpenBLAS".into());
    std::env::set_var("ATEN_CPU_CAPABILITY", "avx2");
    std::env::set_var("OPENBLAS_CORETYPE", "Haswell");
    let quit = symbol(c"gotoblas_dynamic_quit");
    let init = symbol(c"gotoblas_dynamic_init");
    let threads = symbol(c"openblas_set_num_threads");
    let corename = symbol(c"openblas_get_corename");
    if quit.is_null() || init.is_null() || threads.is_null() || corename.is_null() {
        return Err(
            "the BLAS is not a DYNAMIC_ARCH OpenBLAS: its kernels are left as loaded".into(),
        );
    }
    // SAFETY: OpenBLAS's own entry points with these C signatures; no BLAS call has run yet
    // (main's first statement), and its worker threads only run queued BLAS work.
    let name = unsafe {
        std::mem::transmute::<*mut c_void, extern "C" fn()>(quit)();
        std::mem::transmute::<*mut c_void, extern "C" fn()>(init)();
        std::mem::transmute::<*mut c_void, extern "C" fn(c_int)>(threads)(1);
        CStr::from_ptr(std::mem::transmute::<
            *mut c_void,
            extern "C" fn() -> *const c_char,
        >(corename)())
        .to_string_lossy()
        .into_owned()
    };
    if name.eq_ignore_ascii_case("haswell") {
        Ok(())
    } else {
        Err(format!("OpenBLAS kept its {name} kernels"))
    }
}
