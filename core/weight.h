// Filter weights F over the box (paper section 2; READING.md point 8), separable, each 1-d factor
// normalised to integrate to 1 over [-1, 1], so the 3-d weight integrates to 1 over [-1,1]^3.
//
// CONTRACT: used by the job parser and the quadrature.
#pragma once

namespace solidfarm {

enum class Weight { box, bartlett, gaussian };

/// The normalised 1-d weight at t in [-1, 1]: box 1/2, Bartlett 1 - |t|, truncated Gaussian.
double weight_1d(Weight weight, double t);

}  // namespace solidfarm
