/* The LPC1768 registers the port uses, from the LPC176x/5x user manual (UM10360); no
 * vendor SDK needed. */
#ifndef LPC1768_H
#define LPC1768_H

#include <stdint.h>

#define REG(addr) (*(volatile uint32_t *)(addr))

/* system control (chapter 3, 4) */
#define SC_FLASHCFG REG(0x400FC000u)
#define SC_PLL0CON REG(0x400FC080u)
#define SC_PLL0CFG REG(0x400FC084u)
#define SC_PLL0STAT REG(0x400FC088u)
#define SC_PLL0FEED REG(0x400FC08Cu)
#define SC_PCONP REG(0x400FC0C4u)
#define SC_CCLKCFG REG(0x400FC104u)
#define SC_CLKSRCSEL REG(0x400FC10Cu)
#define SC_SCS REG(0x400FC1A0u)
#define SC_PCLKSEL0 REG(0x400FC1A8u)
#define SC_RSID REG(0x400FC180u)

#define PCONP_TIM0 (1u << 1)
#define PCONP_UART0 (1u << 3)
#define PCONP_PWM1 (1u << 6)
#define PCONP_RTC (1u << 9)
#define PCONP_GPIO (1u << 15)

/* pin connect (chapter 8) */
#define PINSEL0 REG(0x4002C000u)
#define PINSEL1 REG(0x4002C004u)
#define PINSEL4 REG(0x4002C010u)
#define PINMODE1 REG(0x4002C044u)

/* fast GPIO (chapter 9) */
#define FIO0DIR REG(0x2009C000u)
#define FIO0PIN REG(0x2009C014u)
#define FIO2DIR REG(0x2009C040u)
#define FIO2SET REG(0x2009C058u)
#define FIO2CLR REG(0x2009C05Cu)

/* GPIO interrupts, on EINT3 (chapter 9.5.6) */
#define IO_INT_STATUS REG(0x40028080u)
#define IO0_INT_CLR REG(0x4002808Cu)
#define IO0_INT_EN_R REG(0x40028090u)
#define IO0_INT_EN_F REG(0x40028094u)

/* UART0 (chapter 14) */
#define U0_RBR REG(0x4000C000u)
#define U0_THR REG(0x4000C000u)
#define U0_DLL REG(0x4000C000u)
#define U0_DLM REG(0x4000C004u)
#define U0_IER REG(0x4000C004u)
#define U0_FCR REG(0x4000C008u)
#define U0_LCR REG(0x4000C00Cu)
#define U0_LSR REG(0x4000C014u)
#define U0_FDR REG(0x4000C028u)
#define LSR_RDR (1u << 0)
#define LSR_ERRORS (0x8Eu)    /* overrun, parity, framing, break */
#define LSR_THRE (1u << 5)

/* PWM1 (chapter 24) */
#define PWM1_TCR REG(0x40018004u)
#define PWM1_PR REG(0x4001800Cu)
#define PWM1_MCR REG(0x40018014u)
#define PWM1_MR0 REG(0x40018018u)
#define PWM1_MR1 REG(0x4001801Cu)
#define PWM1_MR2 REG(0x40018020u)
#define PWM1_PCR REG(0x4001804Cu)
#define PWM1_LER REG(0x40018050u)

/* TIMER0 (chapter 21): the microsecond clock */
#define T0_TCR REG(0x40004004u)
#define T0_TC REG(0x40004008u)
#define T0_PR REG(0x4000400Cu)

/* watchdog (chapter 28) */
#define WDT_MOD REG(0x40000000u)
#define WDT_TC REG(0x40000004u)
#define WDT_FEED REG(0x40000008u)
#define WDT_CLKSEL REG(0x40000010u)

/* RTC general purpose registers: kept across resets while VBAT is powered */
#define RTC_GPREG0 REG(0x40024044u)

/* Cortex-M3 core */
#define SYST_CSR REG(0xE000E010u)
#define SYST_RVR REG(0xE000E014u)
#define SYST_CVR REG(0xE000E018u)
#define NVIC_ISER0 REG(0xE000E100u)
#define IRQ_EINT3 21u

#endif
