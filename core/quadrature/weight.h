// Filter weights F over the box (paper section 2; READING.md point 8), separable, each 1-d factor
// normalised to integrate to 1 over [-1, 1], so the 3-d weight integrates to 1 over [-1,1]^3.
//
// CONTRACT: used by the job parser and the quadrature.
#pragma once

namespace solidfarm {

enum class Weight { box, bartlett, gaussian };

/// The truncated Gaussian's standard deviation in box coordinates: the box edge sits at 2 sigma.
inline constexpr double kGaussianSigma = 0.5;

/// The truncated Gaussian factor of weight_1d, out of line (its normalisation is computed once).
double gaussian_weight_1d(double t);

/// The normalised 1-d weight at t in [-1, 1]: box 1/2, Bartlett 1 - |t|, truncated Gaussian.
/// Zero outside [-1, 1]. Inline: the adaptive rule asks for it at every abscissa of every level.
inline double weight_1d(Weight weight, double t) {
  const double a = t < 0.0 ? -t : t;
  if (!(a <= 1.0)) return 0.0;
  switch (weight) {
    case Weight::box:
      return 0.5;
    case Weight::bartlett:
      return 1.0 - a;
    case Weight::gaussian:
      return gaussian_weight_1d(t);
  }
  return 0.0;
}

/// True when the weight has a kink at t = 0 (Bartlett) that a rule should not straddle.
bool has_kink(Weight weight);

}  // namespace solidfarm
