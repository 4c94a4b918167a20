/* libcurand.so.10 for GPU machines that have none: PyTorch's CUDA 13 wheels bring cuBLAS, the
 * runtime and NVRTC, but not cuRAND. candle opens a cuRAND generator with every CUDA device, and
 * vti draws no random numbers on the GPU (sampling and initialisation draw on the CPU, seeded),
 * so vti's lean build calls cuRAND for these four functions only; scripts/gpu/bundle.sh checks
 * that the binary asks for no others. check.sh uses this only where no real libcurand.so.10 is
 * found. */
#include <stdlib.h>

/* cuRAND's status codes that these functions return. */
enum { CURAND_STATUS_SUCCESS = 0, CURAND_STATUS_NOT_INITIALIZED = 101, CURAND_STATUS_ALLOCATION_FAILED = 102 };

typedef struct {
    unsigned long long seed;
    void *stream;
} generator;

int curandCreateGenerator(generator **g, int rng_type) {
    (void)rng_type;
    *g = calloc(1, sizeof **g);
    return *g ? CURAND_STATUS_SUCCESS : CURAND_STATUS_ALLOCATION_FAILED;
}

int curandDestroyGenerator(generator *g) {
    if (!g) return CURAND_STATUS_NOT_INITIALIZED;
    free(g);
    return CURAND_STATUS_SUCCESS;
}

int curandSetStream(generator *g, void *stream) {
    if (!g) return CURAND_STATUS_NOT_INITIALIZED;
    g->stream = stream;
    return CURAND_STATUS_SUCCESS;
}

int curandSetPseudoRandomGeneratorSeed(generator *g, unsigned long long seed) {
    if (!g) return CURAND_STATUS_NOT_INITIALIZED;
    g->seed = seed;
    return CURAND_STATUS_SUCCESS;
}
