"""Published results of the thesis, for side-by-side comparison only (never used by a model).

Table 3.4 (IAE, ISCE, IADE, IADCE of the single-cylinder rig, a = 20 mm, 3 cycles),
as printed, columns CFFPI, OSFFPI, PI (the ARHNNSMC-AB and ASMIC columns are
outside baselines whose laws the thesis does not give).
"""
from __future__ import annotations

TABLE_3_4_FREQS = (0.1, 0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 7.0)

# index -> controller -> values at TABLE_3_4_FREQS
TABLE_3_4 = {
    'IAE': {
        'cffpi': (0.126, 0.110, 0.210, 0.135, 0.220, 0.468, 0.965, 1.840),
        'osffpi': (0.124, 0.086, 0.182, 0.107, 0.212, 0.267, 0.884, 1.835),
        'pi': (0.253, 0.214, 0.482, 0.253, 0.714, 0.810, 1.050, 1.856),
    },
    'ISCE': {
        'cffpi': (0.0074, 0.0184, 0.0310, 0.1045, 0.3821, 0.4123, 0.7517, 0.8450),
        'osffpi': (0.0045, 0.0148, 0.0246, 0.0795, 0.1546, 0.2662, 0.6213, 1.2463),
        'pi': (0.0064, 0.0014, 0.0187, 0.0025, 0.0353, 0.0543, 0.0733, 0.1672),
    },
    'IADE': {
        'cffpi': (25.89, 11.26, 8.75, 9.73, 10.12, 12.57, 15.70, 18.38),
        'osffpi': (12.89, 3.813, 8.63, 8.75, 9.49, 11.36, 13.56, 17.73),
        'pi': (4.17, 12.41, 8.02, 5.84, 13.57, 15.68, 17.23, 20.02),
    },
    'IADCE': {
        'cffpi': (15.42, 4.56, 3.12, 4.45, 6.54, 10.35, 13.12, 12.38),
        'osffpi': (2.94, 1.95, 2.61, 3.75, 5.79, 7.86, 11.20, 12.60),
        'pi': (17.88, 4.53, 2.91, 3.78, 4.78, 5.21, 5.88, 6.45),
    },
}

# Fig. 3.17 / sec. 3.10 (read from the text): FD pump power and approximate VD savings.
FD_POWER_W = 10.6e3
POWER_SAVED_1HZ_W = 9.0e3   # "about 9 kW at 1 Hz"
POWER_SAVED_9HZ_W = 6.0e3   # "about 6 kW at 9 Hz"
