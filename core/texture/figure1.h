// Figure 1 of the paper (section 1.1): clamping removes energy. f(t) = sum_{n=1}^{N} sin(n t) on
// [-10, 10], and its energy I = integral of f(t)^2, for N = 20, 15, 10 (Parseval's theorem).
#pragma once

namespace solidfarm {

/// f(t) = sum_{n=1}^{terms} sin(n t).
double figure1_signal(int terms, double t);

/// The integral of figure1_signal(terms, t)^2 over [a, b] in closed form:
/// f^2 = (1/2) sum_{n,m} [cos((n - m) t) - cos((n + m) t)], integrated term by term.
double figure1_energy_exact(int terms, double a, double b);

/// The same integral by composite 5-point Gauss-Legendre quadrature on `panels` equal panels
/// (exact for polynomials of degree 9 on each panel); the doc table's numeric column.
double figure1_energy_numeric(int terms, double a, double b, int panels);

}  // namespace solidfarm
