/* Sampler3Fixed: Sampler3 with a fixed clock, its interval the parameter "period" (see ../Sampler3). */
#define FIXED_CLOCK 1
#include "../Sampler3/sampler3.c"
